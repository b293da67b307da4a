"""CI checks of the built distribution: what the wheel holds, and that an installed run assessed its budgets.

    python .ci/check_wheel.py redham-X.whl          the wheel's contents
    python .ci/check_wheel.py --summary summary.json  every engine run of a result folder was assessed
"""
import json
import sys
import zipfile

TOP = "redham"
SUBPACKAGES = ("reduction", "engines", "scenarios", "harness", "reports")
DATA = ("redham/harness/budgets.json",)


def check_wheel(path: str) -> None:
    names = zipfile.ZipFile(path).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert tops == {TOP}, f"the wheel installs top-level names {sorted(tops)}; only {TOP!r} is allowed"
    for sub in SUBPACKAGES:
        assert f"{TOP}/{sub}/__init__.py" in names, f"the wheel lacks {TOP}.{sub}"
    for d in DATA:
        assert d in names, f"the wheel lacks its data file {d}"
    print(f"wheel ok: {len(names)} files, one top-level package {TOP!r}, data {', '.join(DATA)}")


def check_summary(path: str) -> None:
    runs = json.load(open(path))["runs"]
    engine_runs = [r for r in runs if not r["engine"].startswith("reference")]
    assert engine_runs, "the installed run ran no engine"
    for r in engine_runs:
        assert r["status"] == "ok" and r["within_budget"] is True, \
            f"{r['id']}: status {r['status']}, within_budget {r['within_budget']} (want ok and assessed true)"
    print(f"installed run ok: {len(engine_runs)} engine run(s) within their committed budgets")


if __name__ == "__main__":
    check_summary(sys.argv[2]) if sys.argv[1] == "--summary" else check_wheel(sys.argv[1])
