"""The result tables of benchmarks/README.md are not stale against the generated code (issue 26
item 4): every table of C functions with an ops column names the model it was measured on,
and every row's functions are C functions of that model's manifest with the operation counts
the manifest gives (``c_functions[name]["operations_double"]``), the rows those that
benchmarks/bench_functions.py prints now.  The format is benchmarks/function_table.py's, which
the script writes with.  No timing is asserted (the timings are a machine's, the counts the
code's)."""

from __future__ import annotations

import copy
import importlib.util
import json
import shutil
import subprocess
import sys

import pytest

from .conftest import ROOT

README = ROOT / "benchmarks" / "README.md"
GENERATED = ROOT / "generated"


def _function_table():
    spec = importlib.util.spec_from_file_location("bench_function_table", ROOT / "benchmarks" / "function_table.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


ft = _function_table()


def _manifest(model: str = "paper") -> dict:
    return json.loads((GENERATED / model / "manifest.json").read_text())


def _written_table(manifest: dict, model: str = "paper") -> str:
    """What bench_functions.py prints for ``model`` (header lines and table), with made-up timings."""
    rows = ft.build_rows(manifest)
    cols = ["C -O2", "(a) lambdify numpy", "(b) CasADi"]
    for k, r in enumerate(rows):
        r.timings = {"C -O2": 10.0 + k} if r.c_only else {c: 10.0 * (j + 1) + k for j, c in enumerate(cols)}
    head = ft.header_lines(model, f"generated/{model}: structure 0, x.c sha256 0", "2026-12-22 18:00 UTC",
                           "CPU (2 logical CPUs), Linux; load average 1.00 1.00 1.00 at the start, "
                           "1.00 1.00 1.00 at the end", "gcc", "`python3 benchmarks/bench_functions.py --quick`")
    return "## Results\n\n" + "\n".join(head) + "\n\n" + ft.report(rows, cols, "C -O2", manifest) + "\n\nAfter.\n"


def test_readme_tables_match_the_generated_code():
    text = README.read_text()
    tables = [t for t in ft.parse_tables(text) if ft.COL_OPS in t.header]
    assert tables, f"{README}: no result table with an '{ft.COL_OPS}' column found (the check would check nothing)"
    problems = ft.check_tables(text, GENERATED)
    assert not problems, "stale benchmark tables (rerun benchmarks/bench_functions.py and replace them):\n" + \
        "\n".join(problems)


def test_what_the_script_writes_the_check_reads():
    manifest = _manifest()
    text = _written_table(manifest)
    assert ft.check_tables(text, GENERATED) == []
    (table,) = [t for t in ft.parse_tables(text) if ft.COL_OPS in t.header]
    assert table.context["model"] == "paper" and table.context["date"].startswith("2026-12-22")
    assert len(table.rows) == len(ft.build_rows(manifest))


def _one_problem(text: str) -> str:
    problems = ft.check_tables(text, GENERATED)
    assert len(problems) == 1, problems
    assert "\n" not in problems[0]
    return problems[0]


def test_a_changed_operation_count_fails_naming_the_row():
    manifest = _manifest()
    ops = manifest["c_functions"]["slip_smooth_jac_x"]["operations_double"]
    good = f"| slip_smooth jac_x | `slip_smooth_jac_x` | {ops:,} |"
    text = _written_table(manifest)
    assert good in text
    msg = _one_problem(text.replace(good, f"| slip_smooth jac_x | `slip_smooth_jac_x` | {ops + 1:,} |"))
    assert "row 'slip_smooth jac_x'" in msg and f"ops {ops + 1}" in msg and f"has {ops}" in msg


def test_a_function_no_longer_emitted_fails_naming_the_row():
    text = _written_table(_manifest())
    # a row of the old table: per-mode Jacobians are no longer emitted in C
    old = "| slip jac_x | `slip_jac_x` | 503 | 97.4 | 1 | 1 | 1x | 1x | - | - |\n"
    lines = text.splitlines(keepends=True)
    last = max(k for k, line in enumerate(lines) if line.startswith("|"))
    lines.insert(last + 1, old)
    problems = ft.check_tables("".join(lines), GENERATED)
    assert any("row 'slip jac_x'" in p and "slip_jac_x not in the C functions of generated/paper" in p
               for p in problems), problems


def test_a_missing_row_and_a_missing_model_line_fail():
    text = _written_table(_manifest())
    row = next(line for line in text.splitlines() if line.startswith("| slip_smooth rhs |"))
    msg = _one_problem(text.replace(row + "\n", ""))
    assert "prints row 'slip_smooth rhs'" in msg and "the table lacks it" in msg
    no_model = "\n".join(line for line in text.splitlines() if not line.startswith("- model:"))
    msg = _one_problem(no_model)
    assert "no '- model: ...' line" in msg
    no_machine = "\n".join(line for line in text.splitlines() if not line.startswith("- machine:"))
    assert "no '- machine: ...' line" in _one_problem(no_machine)


def test_a_row_whose_function_the_manifest_lacks_is_refused():
    from wmrgen.base.errors import GeneratedMismatch

    manifest = copy.deepcopy(_manifest())
    del manifest["c_functions"]["slip_smooth_jac_p_eval"]
    row = r"row 'slip_smooth jac_p_eval \(per state\)'"
    with pytest.raises(GeneratedMismatch, match=row + r".*function 'slip_smooth_jac_p_eval'"):
        ft.build_rows(manifest, "generated/paper/manifest.json")


def test_the_script_stops_on_a_stale_manifest_without_a_traceback(tmp_path):
    """bench_functions.py exits 2 with one line naming the row, before building or timing anything."""
    folder = tmp_path / "paper"
    shutil.copytree(GENERATED / "paper", folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    del manifest["c_functions"]["slip_smooth_jac_x"]
    (folder / "manifest.json").write_text(json.dumps(manifest))
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_functions.py"), "--model", str(folder),
                           "--quick", "--no-extra"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "row 'slip_smooth jac_x'" in lines[0] and "'slip_smooth_jac_x'" in lines[0], lines
    assert "timing" not in proc.stdout
