"""Result folders: summary.json, trajectories.parquet, timeseries.parquet, written atomically."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: Path, write) -> None:
    """``write(tmp)`` into a temporary file beside ``path``, then rename it over ``path``.

    A reader sees the old file or the new one, never half of one.  ``mkstemp``
    creates 0600; the result gets the mode an ordinary ``open`` would give
    (0666 less the umask, 0644 under 022), so result folders can be shared.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def conformance_failed(c: dict) -> bool:
    """An engine's conformance (summary.json ``conformance``) failed: a check did not hold, or an engine
    call raised; ``unsupported`` (not installed, a model it cannot represent) is not a failure."""
    return c["status"] == "failed" or (c["status"] == "ok" and not c["passed"])


def judgement(summary: dict) -> dict:
    """What a result judged: ``runs`` (engine runs held to a budget), ``verdicts`` (pass or fail, any but
    unsupported), ``conformance`` (engines whose conformance ran) and ``not_judged`` (the ids of engine runs
    that finished with no budget and whose engine has no verdict)."""
    runs = [r for r in summary["runs"] if not r["engine"].startswith("reference")]
    verdicts = {e: v["verdict"] for e, v in (summary.get("verdicts") or {}).items()}
    return {"runs": sum(r.get("within_budget") is not None for r in summary["runs"]),
            "verdicts": sum(v != "unsupported" for v in verdicts.values()),
            "conformance": sum(c["status"] != "unsupported" for c in summary.get("conformance") or []),
            "not_judged": [r["id"] for r in runs if r["status"] == "ok" and r.get("within_budget") is None
                           and verdicts.get(r["engine"], "unsupported") == "unsupported"]}


def exit_status(summary: dict, unjudged_fails: bool = True) -> int:
    """The exit status of ``run``, ``validate`` and ``sweep`` (docs/design.md): 1 when some run failed
    or fell outside its budget, some engine's conformance failed, some verdict is fail, vacuous or
    inconclusive, or (``unjudged_fails``) nothing at all was judged (no budget, no verdict, no
    conformance: exit 0 never means that nothing was checked); else 0.  A sweep runs no conformance
    yet and passes ``unjudged_fails=False``.  (2, unusable input, never gets here.)"""
    bad = any(r["status"] == "failed" or r.get("within_budget") is False for r in summary["runs"])
    bad = bad or any(v["verdict"] in ("fail", "vacuous", "inconclusive")
                     for v in summary.get("verdicts", {}).values())
    bad = bad or any(conformance_failed(c) for c in summary.get("conformance") or [])
    j = judgement(summary)
    return 1 if bad or (unjudged_fails and not (j["runs"] or j["verdicts"] or j["conformance"])) else 0


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(path: Path, obj) -> None:
    atomic_write(Path(path), lambda tmp: Path(tmp).write_text(json.dumps(_jsonable(obj), indent=2)))


def write_parquet(path: Path, df: pd.DataFrame) -> None:
    atomic_write(Path(path), lambda tmp: df.to_parquet(tmp, index=False))


def trajectory_frame(run_id: str, t: np.ndarray, bodies: list[str], com: np.ndarray, quat: np.ndarray) -> pd.DataFrame:
    """Long format: run, t, body, com_x, com_y, com_z, qw, qx, qy, qz (qw >= 0)."""
    S, N = com.shape[:2]
    q = np.where(quat[..., :1] < 0, -quat, quat)
    return pd.DataFrame({
        "run": run_id, "t": np.repeat(t, N), "body": np.tile(bodies, S),
        "com_x": com[..., 0].ravel(), "com_y": com[..., 1].ravel(), "com_z": com[..., 2].ravel(),
        "qw": q[..., 0].ravel(), "qx": q[..., 1].ravel(), "qy": q[..., 2].ravel(), "qz": q[..., 3].ravel(),
    })


def trajectory_arrays(df: pd.DataFrame, n_bodies: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, com (S, N, 3), quat (S, N, 4)) of one run's rows of a :func:`trajectory_frame` (sample-major,
    bodies in model order)."""
    S = len(df) // n_bodies
    t = df["t"].to_numpy()[::n_bodies]
    com = df[["com_x", "com_y", "com_z"]].to_numpy().reshape(S, n_bodies, 3)
    quat = df[["qw", "qx", "qy", "qz"]].to_numpy().reshape(S, n_bodies, 4)
    return t, com, quat
