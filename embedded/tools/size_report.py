#!/usr/bin/env python3
"""Code size per function and the worst stack path of the stepper, from a build of
embedded/Makefile (no numbers are typed: everything is read from the build).

Sizes: the linker map of size.elf (size/size_main.c: config_default, init, step, linked
with --gc-sections).  Every input section that the linker kept is attributed to the
object it came from: the dynamics (<prefix>.c), the stepper (<prefix>_hybrid.c), newlib's
libm / libc, libgcc, and the start-up and main.  "Code" is what arm-none-eabi-size
counts as text (.text, .rodata, .ARM.exidx: flash); .data is RAM with an initial
value copied from flash.

Stack: the worst path from <prefix>_step through the call graph, summing the frames.
  - frames of the generated functions: GCC's -fstack-usage (.su files), all "static"
    (fixed size, no alloca or VLA);
  - calls: GCC's -fcallgraph-info=su (.ci files: the call graph after inlining), joined
    with the bl / b.w branches to other functions in the disassembly of the linked ELF
    (calls GCC itself emits, e.g. memcpy for a struct copy, are there);
  - library functions (newlib's libm/libc, libgcc) are not compiled with -fstack-usage:
    their frames are read from the disassembly, the sum of every push / vpush /
    sub sp,#n in the function (an upper bound when a function has several prologues).
A call at the end of a function (b.w, a tail call) is counted as a nested call: an
upper bound.  Recursion would make the bound infinite; it is reported.

    python3 embedded/tools/size_report.py --build embedded/build/paper-float --prefix wmrgen_paper
    python3 embedded/tools/size_report.py ... --json            # for tests/test_embedded.py
    python3 embedded/tools/size_report.py ... --readme embedded/README.md   # rewrite its table
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

BEGIN, END = "<!-- size-report:begin (tools/size_report.py writes this part) -->", "<!-- size-report:end -->"
CODE_SECTIONS = (".text", ".ARM.exidx", ".rodata")  # output sections counted as code (flash)
DATA_SECTIONS = (".data",)
BSS_SECTIONS = (".bss", ".stack")


# ---- sizes -------------------------------------------------------------------------------

def component(obj: str, prefix: str, suffix: str) -> str:
    name = obj.rsplit("/", 1)[-1]
    m = re.search(r"\(([^)]+)\)$", name)
    member = m.group(1) if m else name
    if member == f"{prefix}_hybrid{suffix}.o":
        return "stepper"
    if member == f"{prefix}{suffix}.o":
        return "dynamics"
    if "libm" in name and m:
        return "libm"
    if ("libc" in name or "libc_nano" in name) and m:
        return "libc"
    if "libgcc" in name:
        return "libgcc"
    return "start-up/main"


def parse_map(path: Path):
    """Input sections kept by the linker: (output section, input section, address, size, object)."""
    lines = path.read_text().splitlines()
    try:
        start = next(i for i, l in enumerate(lines) if l.startswith("Linker script and memory map"))
    except StopIteration:
        raise SystemExit(f"{path}: not a GNU ld map file") from None
    out, rows, pending = None, [], None
    for line in lines[start + 1:]:
        if re.match(r"^(\.[\w.]+|/DISCARD/)(\s|$)", line):  # an output section
            out, pending = line.split()[0], None
            continue
        m = re.match(r"^ (\.\S+)\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S.*)$", line)
        if m:  # an input section on one line
            rows.append((out, m.group(1), int(m.group(2), 16), int(m.group(3), 16), m.group(4).strip()))
            pending = None
            continue
        m = re.match(r"^ (\.\S+)\s*$", line)
        if m:  # a long input section name: address, size and object on the next line
            pending = m.group(1)
            continue
        m = re.match(r"^\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S.*)$", line)
        if m and pending:
            rows.append((out, pending, int(m.group(1), 16), int(m.group(2), 16), m.group(3).strip()))
            pending = None
            continue
        m = re.match(r"^ \*fill\*\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)", line)
        if m:
            rows.append((out, "*fill*", int(m.group(1), 16), int(m.group(2), 16), "(alignment)"))
        pending = None
    return rows


def elf_symbols(build: Path, elf: str):
    """(address, size, type, name) of the ELF's sized symbols."""
    out = []
    for line in run([tool(build, "nm"), "--print-size", "--defined-only", str(build / elf)]).splitlines():
        parts = line.split()
        if len(parts) == 4:
            out.append((int(parts[0], 16), int(parts[1], 16), parts[2], parts[3]))
    return out


def sizes(build: Path, prefix: str, suffix: str, elf: str = "size.elf") -> dict:
    """Bytes per component and per function (a symbol of the ELF inside a kept input
    section of that component; what no symbol covers -- string literals, padding -- is
    listed per section)."""
    rows = parse_map(build / elf.replace(".elf", ".map"))
    syms = elf_symbols(build, elf)
    per_fn: dict = defaultdict(int)
    totals: dict = defaultdict(lambda: {"code": 0, "data": 0, "bss": 0})
    for out, sec, addr, n, obj in rows:
        if n == 0 or out is None:
            continue
        kind = ("code" if out.startswith(CODE_SECTIONS) else "data" if out.startswith(DATA_SECTIONS)
                else "bss" if out.startswith(BSS_SECTIONS) else None)
        if kind is None:
            continue
        comp = (component(obj, prefix, suffix) if obj != "(alignment)"
                else "stack (linker script)" if out == ".stack" else "alignment")
        totals[comp][kind] += n
        if kind != "code":
            continue
        inside = sorted((a & ~1, sz, t, name) for a, sz, t, name in syms if addr <= (a & ~1) < addr + n and sz > 0)
        covered, end = 0, addr
        for a, sz, t, name in inside:
            if a < end:
                continue  # an alias or a symbol inside another one: counted once
            end = a + sz
            label = name if t.lower() == "t" else f"{name} (constants)"
            per_fn[(comp, label)] += sz
            covered += sz
        if n > covered:
            what = "alignment" if comp == "alignment" else \
                "string literals" if ".str" in sec else "literals and padding"
            per_fn[(comp, f"({what})")] += n - covered
    text = run([tool(build, "size"), "-A", str(build / elf)])
    sections = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sections[parts[0]] = int(parts[1])
    berkeley = run([tool(build, "size"), str(build / elf)]).splitlines()[1].split()
    return {"per_function": [{"component": c, "function": f, "bytes": n} for (c, f), n in per_fn.items()],
            "components": {k: dict(v) for k, v in totals.items()},
            "size": {"text": int(berkeley[0]), "data": int(berkeley[1]), "bss": int(berkeley[2])},
            "sections": sections}


# ---- stack ------------------------------------------------------------------------------

def parse_su(build: Path) -> dict[str, tuple[int, str]]:
    frames = {}
    for su in sorted(build.glob("**/*.su")):
        for line in su.read_text().splitlines():
            where, nbytes, kind = line.rsplit("\t", 2)
            name = where.rsplit(":", 1)[-1]
            frames[name] = (int(nbytes), kind)
    return frames


def parse_ci(build: Path) -> tuple[dict[str, set], set]:
    """Call edges (callee names) of the functions compiled with -fcallgraph-info."""
    edges: dict = defaultdict(set)
    defined = set()
    for ci in sorted(build.glob("**/*.ci")):
        names = {}
        node = r'node: \{ title: "([^"]+)" label: "([^"\\]+)\\n[^"]*?"( shape : ellipse)?'
        for m in re.finditer(node, ci.read_text()):
            names[m.group(1)] = m.group(2)
            if not m.group(3):
                defined.add(m.group(2))
        for m in re.finditer(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', ci.read_text()):
            edges[names.get(m.group(1), m.group(1))].add(names.get(m.group(2), m.group(2)))
    return edges, defined


def disassembly(build: Path, elf: str) -> tuple[dict[str, int], dict[str, set]]:
    """Frame bytes (push/vpush/sub sp) and branch targets of every function of the ELF."""
    text = run([tool(build, "objdump"), "-d", "--no-show-raw-insn", str(build / elf)])
    frames: dict = defaultdict(int)
    calls: dict = defaultdict(set)
    fn = None
    for line in text.splitlines():
        m = re.match(r"^[0-9a-f]+ <([^>]+)>:$", line)
        if m:
            fn = m.group(1)
            frames[fn] += 0
            continue
        if fn is None or not re.match(r"^\s+[0-9a-f]+:\t", line):
            continue
        ins = line.split("\t", 1)[1].strip()
        m = re.match(r"^(push(?:\.w)?|stmdb(?:\.w)?\s+sp!,)\s*\{([^}]*)\}", ins)
        if m:
            regs = m.groups()[-1]
            frames[fn] += 4 * count_regs(regs)
            continue
        m = re.match(r"^vpush(?:\.\d+)?\s+\{([^}]*)\}", ins) or re.match(r"^vstmdb(?:\.\d+)?\s+sp!,\s*\{([^}]*)\}", ins)
        if m:
            regs = m.group(1)
            width = 8 if "d" in regs else 4
            frames[fn] += width * count_regs(regs)
            continue
        m = re.match(r"^sub(?:w|\.w)?\s+sp,\s*(?:sp,\s*)?#(\d+)", ins)
        if m:
            frames[fn] += int(m.group(1))
            continue
        m = re.match(r"^(bl|b\.w|b)\s+[0-9a-f]+ <([^>+]+)>", ins)
        if m and m.group(2) != fn:
            calls[fn].add(m.group(2))
    return dict(frames), dict(calls)


def count_regs(regs: str) -> int:
    n = 0
    for part in regs.split(","):
        part = part.strip()
        m = re.match(r"^([a-z]+)(\d+)-[a-z]+(\d+)$", part)
        n += int(m.group(3)) - int(m.group(2)) + 1 if m else 1 if part else 0
    return n


def stack(build: Path, prefix: str, suffix: str, elf: str = "size.elf", root: str | None = None) -> dict:
    root = root or f"{prefix}_step{suffix}"
    su = parse_su(build)
    ci_edges, ci_defined = parse_ci(build)
    asm_frames, asm_calls = disassembly(build, elf)

    def frame(fn):
        if fn in su and fn in ci_defined:
            return su[fn][0], "su"
        if fn in asm_frames:
            return asm_frames[fn], "disassembly"
        return 0, "unknown"

    def callees(fn):
        out = set(ci_edges.get(fn, ())) | set(asm_calls.get(fn, ()))
        return {c for c in out if c in asm_frames or c in su}  # functions in the linked program

    best: dict = {}
    on_path: set = set()
    recursion = []

    def worst(fn):
        if fn in best:
            return best[fn]
        if fn in on_path:
            recursion.append(fn)
            return 0, [fn]
        on_path.add(fn)
        below, path = 0, []
        for c in sorted(callees(fn)):
            n, p = worst(c)
            if n > below:
                below, path = n, p
        on_path.discard(fn)
        best[fn] = (frame(fn)[0] + below, [fn, *path])
        return best[fn]

    total, path = worst(root)
    dynamic = sorted(f for f, (_n, k) in su.items() if k != "static")
    return {"root": root, "bytes": total, "path": [{"function": f, "frame": frame(f)[0], "source": frame(f)[1]}
                                                    for f in path],
            "recursion": sorted(set(recursion)), "dynamic_frames": dynamic}


# ---- double-precision check ----------------------------------------------------------------

DOUBLE_HELPER = re.compile(r"^__aeabi_(d\w+|\w+2d)$|^__(?!math_)\w*df\d?$|^__\w*(sfdf|dfsf|dfsi|sidf|dfdi|didf)\d?$")
DOUBLE_LIBM = {"sin", "cos", "tan", "sincos", "sqrt", "fabs", "fmax", "fmin", "pow", "exp", "log", "atan2", "atan",
               "asin", "acos", "floor", "ceil", "fmod", "hypot", "tanh", "sinh", "cosh", "copysign", "expm1",
               "scalbn", "__ieee754_rem_pio2", "__kernel_sin", "__kernel_cos", "__kernel_rem_pio2"}


def double_code(build: Path, elf: str) -> list[str]:
    """Symbols of double-precision arithmetic in the linked ELF (libgcc's soft-double
    helpers, double libm), and whether any instruction touches a double register."""
    nm = run([tool(build, "nm"), "--defined-only", str(build / elf)])
    syms = {line.split()[-1] for line in nm.splitlines() if line.strip()}
    found = sorted(s for s in syms if DOUBLE_HELPER.match(s) or s in DOUBLE_LIBM)
    text = run([tool(build, "objdump"), "-d", "--no-show-raw-insn", str(build / elf)])
    for line in text.splitlines():
        if re.search(r"\tv\w*\.f64\b", line):  # an FPv4-SP has no double instructions at all
            found.append("f64 instruction: " + line.strip())
            break
    return found


HEAP = {"malloc", "free", "calloc", "realloc", "_malloc_r", "_free_r", "_calloc_r", "_realloc_r", "_sbrk", "_sbrk_r",
        "sbrk", "__malloc_av_"}


def heap_symbols(build: Path, elf: str) -> list[str]:
    """Heap functions linked into the ELF (none: nothing allocates)."""
    syms = {l.split()[-1] for l in run([tool(build, "nm"), str(build / elf)]).splitlines() if l.strip()}
    return sorted(syms & HEAP)


# ---- output ------------------------------------------------------------------------------

def tool(build: Path, name: str) -> str:
    return f"arm-none-eabi-{name}"


def run(cmd) -> str:
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout


def report(build: Path, prefix: str, suffix: str) -> dict:
    s = sizes(build, prefix, suffix)
    comps = s["components"]
    generated = sum(comps.get(c, {}).get("code", 0) for c in ("dynamics", "stepper"))
    return {"build": str(build), "prefix": prefix, "suffix": suffix, "sizes": s,
            "generated_code": generated,
            "generated_data": sum(comps.get(c, {}).get("data", 0) + comps.get(c, {}).get("bss", 0)
                                  for c in ("dynamics", "stepper")),
            "stack": stack(build, prefix, suffix),
            "stack_init": stack(build, prefix, suffix, root=f"{prefix}_init{suffix}"),
            "heap": heap_symbols(build, "size.elf"),
            "double_code": double_code(build, "size.elf")}


ORDER = ["dynamics", "stepper", "libm", "libc", "libgcc", "start-up/main", "alignment", "stack (linker script)"]


def markdown(r: dict, cflags: str = "") -> str:
    s = r["sizes"]
    comps = s["components"]
    rows = sorted(s["per_function"], key=lambda e: (ORDER.index(e["component"]) if e["component"] in ORDER else 99,
                                                    -e["bytes"], e["function"]))
    precision = "float" if r["suffix"] else "double"
    out = [f"Measured by `tools/size_report.py` from `{Path(r['build']).name}/size.elf` "
           f"(config_default, init and step of `{r['prefix']}`, {precision}, linked with `--gc-sections`, "
           "no printf).", ""]
    out += ["| component | code [B] | data [B] | bss [B] |", "|---|---:|---:|---:|"]
    for c in ORDER:
        if c in comps:
            v = comps[c]
            out.append(f"| {c} | {v['code']} | {v['data']} | {v['bss']} |")
    out.append(f"| **dynamics + stepper (the generated code)** | **{r['generated_code']}** | "
               f"{r['generated_data']} | |")
    out.append(f"| **whole program** (`arm-none-eabi-size`: text, data, bss) | **{s['size']['text']}** | "
               f"{s['size']['data']} | {s['size']['bss']} |")
    out += ["", "Per function (code: .text.<function>; constants: .rodata of that file):", "",
            "| component | function | bytes |", "|---|---|---:|"]
    for e in rows:
        out.append(f"| {e['component']} | `{e['function']}` | {e['bytes']} |")
    st = r["stack"]
    out += ["", f"Worst stack path from `{st['root']}`: **{st['bytes']} B** "
            "(frames: `-fstack-usage` for the generated code, the disassembly for newlib):", "",
            "| function | frame [B] | from |", "|---|---:|---|"]
    for e in st["path"]:
        out.append(f"| `{e['function']}` | {e['frame']} | {e['source']} |")
    if st["recursion"]:
        out.append(f"\nRecursion (no finite bound): {', '.join(st['recursion'])}")
    si = r["stack_init"]
    out.append("")
    out.append(f"From `{si['root']}`: {si['bytes']} B (" + " > ".join(f"`{e['function']}` {e['frame']}"
                                                              for e in si["path"]) + ").")
    out.append("")
    out.append("Heap functions in the linked program: " + (", ".join(r["heap"]) or "none") + ".")
    out.append("Double-precision code in the linked program: " + (", ".join(r["double_code"]) or "none") + ".")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build", type=Path, required=True)
    ap.add_argument("--prefix", required=True, help="the model's C prefix, e.g. wmrgen_paper")
    ap.add_argument("--suffix", default="_f", help="_f for the float build (default), '' for double")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--readme", type=Path, help="rewrite the part of this file between the size-report markers")
    a = ap.parse_args(argv)
    r = report(a.build, a.prefix, a.suffix)
    if a.json:
        print(json.dumps(r, indent=1))
        return 0
    md = markdown(r)
    if a.readme:
        text = a.readme.read_text()
        if BEGIN not in text or END not in text:
            raise SystemExit(f"{a.readme}: no size-report markers")
        head, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        a.readme.write_text(f"{head}{BEGIN}\n{md}\n{END}{tail}")
        print(f"wrote the size report into {a.readme}")
    else:
        print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
