# Build the generated dynamics and hybrid core of one model for a microcontroller, a
# static library of them, an example firmware for QEMU's Cortex-M4F board, and a size
# report.  GNU make; the ARM toolchain (gcc-arm-none-eabi, libnewlib-arm-none-eabi) and,
# to run the firmware, qemu-system-arm.
#
#   make -C embedded MODEL=paper                  library + firmware + size program (float)
#   make -C embedded MODEL=paper PRECISION=double
#   make -C embedded lib CPU_FLAGS="-mcpu=cortex-m7 -mthumb -mfloat-abi=hard -mfpu=fpv5-d16"
#   make -C embedded run                          the firmware on qemu-system-arm -M mps2-an386
#   make -C embedded run ARGS="case=II bound=8"
#   make -C embedded size                         arm-none-eabi-size, and the per-function table
#   make -C embedded report                       the same, written into README.md
#
# Outputs in $(BUILD) (default build/<model>-<precision>/):
#   lib<prefix>.a      the library: dynamics + hybrid core, -ffunction-sections (link with
#                      --gc-sections: only what the stepper reaches is kept)
#   fw.elf             the example firmware (example/main.c + support/ + qemu/), MODEL=paper only
#   size.elf           size/size_main.c: just config_default, init and step (no printf)
#   *.su, *.ci         -fstack-usage frames and -fcallgraph-info call graphs (the stack report)
#   *.map              linker maps (the size report)

MODEL      ?= paper
PRECISION  ?= float
PREFIX     ?= wmrgen_$(MODEL)
CPU_FLAGS  ?= -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
OPT        ?= -Os
# sqrt and friends inline as VSQRT (the core checks finiteness itself); set MATH_FLAGS= to
# keep errno semantics
MATH_FLAGS ?= -fno-math-errno
WERROR     ?= -Werror
# newlib-nano: a smaller libc (its reentrancy struct is 1 KB smaller); SPECS= for the full newlib
SPECS      ?= --specs=nano.specs
CROSS      ?= arm-none-eabi-
QEMU       ?= qemu-system-arm
PYTHON     ?= python3
ARGS       ?=
# COUNT_CALLS=1: a measurement firmware that counts the stepper's calls into the dynamics
# (support/count_calls.c, ld --wrap); its cost figures include the counting
COUNT_CALLS ?=

HERE  := $(patsubst %/,%,$(dir $(abspath $(lastword $(MAKEFILE_LIST)))))
GEN   ?= $(abspath $(HERE)/../generated/$(MODEL)/c)
# the runtime's C (the structured mode solve the hybrid core includes)
CSRC  ?= $(abspath $(HERE)/../wmrgen/csrc)
BUILD ?= $(HERE)/build/$(MODEL)-$(PRECISION)

CC      := $(CROSS)gcc
AR      := $(CROSS)ar
SIZE    := $(CROSS)size
NM      := $(CROSS)nm

ifeq ($(PRECISION),float)
SFX       := _f
PREC_DEFS :=
PREC_WARN := -Wdouble-promotion -Wfloat-conversion
else ifeq ($(PRECISION),double)
SFX       :=
PREC_DEFS := -DWMRGEN_DOUBLE
PREC_WARN :=
else
$(error PRECISION must be float or double, not $(PRECISION))
endif

LIB_SRCS := $(GEN)/$(PREFIX)$(SFX).c $(GEN)/$(PREFIX)_hybrid$(SFX).c
LIB_OBJS := $(BUILD)/lib/$(PREFIX)$(SFX).o $(BUILD)/lib/$(PREFIX)_hybrid$(SFX).o
LIB      := $(BUILD)/lib$(PREFIX)$(SFX).a
LDSCRIPT := $(HERE)/qemu/mps2_an386.ld

WARN     := -Wall -Wextra -pedantic $(WERROR) $(PREC_WARN)
CFLAGS   := -std=c99 $(CPU_FLAGS) $(OPT) $(MATH_FLAGS) -ffunction-sections -fdata-sections $(WARN)
# the stack report: a frame per function (.su) and the call graph with the frames (.ci)
CFLAGS   += -fstack-usage -fcallgraph-info=su
LDFLAGS  := $(CPU_FLAGS) $(SPECS) -nostartfiles -T $(LDSCRIPT) -Wl,--gc-sections
LDLIBS   := -lm -lc -lgcc
INC      := -I$(GEN) -I$(CSRC) -I$(HERE)/support

FW_SRCS  := $(HERE)/example/main.c $(HERE)/support/report.c $(HERE)/qemu/startup.c $(HERE)/qemu/board_qemu.c
ifeq ($(COUNT_CALLS),1)
WRAPPED  := $(foreach m,slip noslip slip_r slip_l,$(m)_rhs $(m)_crossing) first_crossing velocity_reset \
            slip_velocities select
FW_SRCS  += $(HERE)/support/count_calls.c
FW_WRAP  := $(foreach f,$(WRAPPED),-Wl,--wrap=$(PREFIX)_$(f)$(SFX))
CFLAGS   += -DWMRGEN_COUNT_CALLS
endif
FW_OBJS  := $(patsubst $(HERE)/%.c,$(BUILD)/%.o,$(FW_SRCS))
SZ_SRCS  := $(HERE)/size/size_main.c $(HERE)/qemu/startup.c $(HERE)/qemu/board_qemu.c
SZ_OBJS  := $(patsubst $(HERE)/%.c,$(BUILD)/%.o,$(SZ_SRCS))

# QEMU: the Cortex-M4F board, semihosting (output, exit code, the command line ARGS),
# -icount shift=0: 1 ns of virtual time per instruction (SysTick then counts instructions)
comma := ,
empty :=
space := $(empty) $(empty)
SH_ARGS := $(subst $(space),,$(foreach a,$(ARGS),$(comma)arg=$(a)))
QEMU_FLAGS := -M mps2-an386 -nographic -icount shift=0 \
              -semihosting-config enable=on,target=native,arg=fw$(SH_ARGS)

.PHONY: all lib fw size report run clean check-gen

ifeq ($(MODEL),paper)
all: lib fw $(BUILD)/size.elf
else
all: lib $(BUILD)/size.elf
endif

lib: $(LIB)
ifeq ($(MODEL),paper)
fw: $(BUILD)/fw.elf
run: $(BUILD)/fw.elf
	$(QEMU) $(QEMU_FLAGS) -kernel $<
else
fw run:
	@echo "the example firmware (example/main.c) is written for MODEL=paper; 'make lib' and 'make size' work for any model" >&2; exit 1
endif

check-gen:
	@test -f $(GEN)/$(PREFIX)_hybrid$(SFX).c || { echo "no $(GEN)/$(PREFIX)_hybrid$(SFX).c: run 'wmrgen derive' for $(MODEL)" >&2; exit 1; }

$(BUILD)/lib/%.o: $(GEN)/%.c $(CSRC)/wm_structured.c $(CSRC)/wm_structured.h | check-gen
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -I$(GEN) -I$(CSRC) -c $< -o $@

$(LIB): $(LIB_OBJS)
	rm -f $@
	$(AR) rcs $@ $^

# the example and support files: -Wdouble-promotion also here (no double code in the firmware)
$(BUILD)/%.o: $(HERE)/%.c | check-gen
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(PREC_DEFS) $(INC) -DWMRGEN_PREFIX=$(PREFIX) \
	    -DWMRGEN_HYBRID_HEADER='"$(PREFIX)_hybrid$(SFX).h"' -c $< -o $@

$(BUILD)/fw.elf: $(FW_OBJS) $(LIB) $(LDSCRIPT)
	$(CC) $(LDFLAGS) $(FW_WRAP) -Wl,-Map=$(BUILD)/fw.map $(FW_OBJS) $(LIB) $(LDLIBS) -o $@

$(BUILD)/size.elf: $(SZ_OBJS) $(LIB) $(LDSCRIPT)
	$(CC) $(LDFLAGS) -Wl,-Map=$(BUILD)/size.map $(SZ_OBJS) $(LIB) $(LDLIBS) -o $@

size: $(BUILD)/size.elf
	$(SIZE) $(LIB_OBJS) $(BUILD)/size.elf
	$(PYTHON) $(HERE)/tools/size_report.py --build $(BUILD) --prefix $(PREFIX) --suffix '$(SFX)'

report: $(BUILD)/size.elf
	$(PYTHON) $(HERE)/tools/size_report.py --build $(BUILD) --prefix $(PREFIX) --suffix '$(SFX)' --readme $(HERE)/README.md

clean:
	rm -rf $(BUILD)
