"""Build the example firmware, run it on QEMU, read its report, and replay the same
scenarios on the host (the generated stepper through ctypes, and the adaptive
reference).  Used by tests/test_embedded.py and benchmarks/bench_embedded.py.

    from firmware import build, run_qemu, parse, host_run
    elf = build(Path("/tmp/b"))                     # make -C embedded BUILD=/tmp/b
    report = parse(run_qemu(elf, ["bound=16"]))     # {"calib": ..., "cases": {"case_III": Case, ...}}
    host = host_run("case_II", "double", bound=16)  # the same loop on the host's stepper
"""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

EMBEDDED = Path(__file__).resolve().parent.parent
ROOT = EMBEDDED.parent
STEP = 1e-3
N_STEPS = 10_000
REPORT_EVERY = 1000

# The firmware's scenarios (example/main.c): torque law, mu.
CASES = {
    "case_III": dict(mu=0.7, law="constant", torques=(3.0, 5.0)),
    "case_II": dict(mu=0.1, law="sinusoid", amplitude=4.0),
}

QEMU_MACHINE = "mps2-an386"


def qemu_command(elf: Path, args=()) -> list[str]:
    """The emulator: Cortex-M4F board, no display, semihosting (the firmware's output and
    exit code, its command line from arg=...), -icount shift=0 (1 ns of virtual time per
    instruction: the SysTick counter then counts instructions, 40 per tick at 25 MHz)."""
    sh = ",".join(["enable=on", "target=native", "arg=fw", *(f"arg={a}" for a in args)])
    return ["qemu-system-arm", "-M", QEMU_MACHINE, "-nographic", "-icount", "shift=0",
            "-semihosting-config", sh, "-kernel", str(elf)]


def make(build_dir: Path, *targets: str, **variables: str) -> subprocess.CompletedProcess:
    cmd = ["make", "-C", str(EMBEDDED), f"BUILD={build_dir}", *(f"{k}={v}" for k, v in variables.items()), *targets]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


def build(build_dir: Path, **variables: str) -> Path:
    """make -C embedded BUILD=build_dir [VAR=value ...] all; the firmware's path."""
    make(build_dir, "all", **variables)
    return build_dir / "fw.elf"


def run_qemu(elf: Path, args=(), timeout: float = 300.0) -> str:
    """The firmware's semihosting output (QEMU writes it to stderr); fails on a non-zero
    exit code or a timeout."""
    proc = subprocess.run(qemu_command(elf, args), capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)
    text = proc.stderr + proc.stdout
    if proc.returncode != 0:
        raise RuntimeError(f"firmware exited with {proc.returncode}:\n{text[-4000:]}")
    return text


def f32(hexbits: str) -> float:
    return struct.unpack(">f", bytes.fromhex(hexbits))[0]


def bits(s: str) -> list[float]:
    out = []
    for h in s.split(","):
        out.append(f32(h) if len(h) == 8 else struct.unpack(">d", bytes.fromhex(h))[0])
    return out


@dataclass
class Case:
    name: str
    header: dict
    poses: list = field(default_factory=list)  # (t, x, y, phi, mode) every second, exact
    switches: list = field(default_factory=list)  # (t, from, to, crossing)
    work: list = field(default_factory=list)  # steps that needed more than one sub-step
    end: dict = field(default_factory=dict)
    cost: dict = field(default_factory=dict)
    stack: dict = field(default_factory=dict)


def fields(line: str) -> dict:
    return dict(re.findall(r"(\w+)=(\S+)", line))


def parse(text: str) -> dict:
    """The firmware's report: {"calib": {...}, "cases": {name: Case}, "done": {...}}."""
    out: dict = {"calib": {}, "cases": {}, "done": None}
    case = None
    for line in text.splitlines():
        kind = line.split(" ", 1)[0]
        f = fields(line)
        if kind == "calib":
            out["calib"] = {k: int(v) for k, v in f.items()}
        elif kind == "case":
            case = out["cases"][f["name"]] = Case(f["name"], f)
        elif kind == "pose" and case:
            t, x, y, phi = bits(f["bits"])
            case.poses.append((t, x, y, phi, f["mode"]))
        elif kind == "switch" and case:
            case.switches.append((bits(f["bits"])[0], f["from"], f["to"], f["crossing"]))
        elif kind == "work" and case:
            case.work.append({k: int(v) for k, v in f.items()})
        elif kind == "end" and case:
            case.end = f
        elif kind == "cost" and case:
            case.cost = {k: (int(v) if v.isdigit() else v) for k, v in f.items()}
        elif kind == "stack" and case:
            case.stack = {k: int(v) for k, v in f.items()}
        elif kind == "done":
            out["done"] = f
        elif kind == "FAULT":
            raise RuntimeError(line)
    return out


def insns_per_tick(calib: dict) -> float:
    """Instructions per counter tick, from the firmware's calibration loop (40 under
    -icount shift=0 with SysTick at 25 MHz)."""
    return calib["insns"] / calib["ticks"]


# ---- the host ------------------------------------------------------------------------------

_SIM = {}


def simulator():
    if "sim" not in _SIM:
        import sys
        sys.path.insert(0, str(ROOT))
        from wmrgen.sim import Options, Simulator
        _SIM["sim"] = Simulator("paper", Options(integrator="c"))
    return _SIM["sim"]


def torque_law(name: str):
    from wmrgen.torques import Constant, Sinusoid
    c = CASES[name]
    return Constant(*c["torques"]) if c["law"] == "constant" else Sinusoid(c["amplitude"])


def host_run(name: str, precision: str, bound: int | None = None, t_end: float = N_STEPS * STEP) -> Case:
    """The firmware's loop on the host: the generated stepper (double or float) through
    ctypes, the torque at each step's midpoint, the pose every second, the switches."""
    from wmrgen.sim.core import load_stepper
    sim = simulator()
    stp = load_stepper(sim.model, precision)
    spec = sim.spec
    extra = {} if bound is None else {"max_substeps": int(bound)}
    cfg = stp.config(sim.model.parameters(mu=CASES[name]["mu"]), **extra)
    law = torque_law(name)
    x0 = [0.0] * len(sim.model.state_labels)
    rc, st = stp.init(cfg, x0, law(0.0, x0))
    assert rc == 0, rc
    case = Case(name, {"bound": cfg.max_substeps})
    case.poses.append((float(st.t), float(st.x[0]), float(st.x[1]), float(st.x[2]), spec.names[st.mode]))
    approx = 0
    n = round(t_end / STEP)
    for k in range(n):
        u = law((k + 0.5) * STEP, x0)
        rc = stp.step(cfg, st, u, STEP)
        approx += bool(rc & spec.approximate)
        for q in range(min(st.step_switches, 16)):
            e = st.switch_log[q]
            case.switches.append((float(e.t), spec.names[e.from_], spec.names[e.to],
                                  spec.modes[e.from_].crossings[e.crossing].label))
        if spec.status_name(rc) not in ("OK", "SWITCHED"):
            break
        if (k + 1) % REPORT_EVERY == 0:
            case.poses.append((float(st.t), float(st.x[0]), float(st.x[1]), float(st.x[2]), spec.names[st.mode]))
    case.end = {"status": rc & spec.status_mask, "approx": approx, "work_max": st.work_max, "switches": st.switches,
                "x": [float(v) for v in st.x]}
    return case


def reference_run(name: str, t_end: float = N_STEPS * STEP):
    """The adaptive reference (the compiled core's DOP853 with event location)."""
    sim = simulator()
    return sim.run(torques=torque_law(name), t_end=t_end, mu=CASES[name]["mu"])


def pose_at(ref, t: float):
    """The reference's pose at time t (its samples on the 0.01 s output grid include t)."""
    import numpy as np
    i = int(np.argmin(np.abs(ref.t - t)))
    assert abs(ref.t[i] - t) < 1e-9, (ref.t[i], t)
    return ref.x[i, :3]


def tools_available() -> dict[str, bool]:
    return {p: shutil.which(p) is not None for p in ("arm-none-eabi-gcc", "qemu-system-arm", "make")}


if __name__ == "__main__":  # a quick look: build, run, print
    import sys
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        elf = build(Path(tmp))
        text = run_qemu(elf, sys.argv[1:])
        print(text)
        r = parse(text)
        print({k: (len(c.poses), len(c.switches), c.cost) for k, c in r["cases"].items()})
