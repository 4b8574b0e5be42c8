"""Helpers for the RL tests: run the baselines scripts headless and single-threaded."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def script_env() -> dict:
    """Headless, single-threaded environment for script subprocesses."""
    env = dict(os.environ)
    env.update(
        MPLBACKEND="Agg",
        SDL_VIDEODRIVER="dummy",
        SDL_AUDIODRIVER="dummy",
        OMP_NUM_THREADS="1",
        MKL_NUM_THREADS="1",
        PYTHONPATH=str(ROOT) + os.pathsep + env.get("PYTHONPATH", ""),
        RAY_DEDUP_LOGS="0",
    )
    return env


def run_script(name: str, *args, timeout: float = 240) -> subprocess.CompletedProcess:
    """Run ``baselines/<name>`` (or a path under the repo) with ``--torch-threads 1``."""
    path = ROOT / name if "/" in name else ROOT / "baselines" / name
    cmd = [sys.executable, str(path), *map(str, args)]
    proc = subprocess.run(
        cmd, env=script_env(), capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )
    if proc.returncode != 0:
        raise AssertionError(
            f"{' '.join(cmd)} failed ({proc.returncode})\n--- stdout\n{proc.stdout[-4000:]}"
            f"\n--- stderr\n{proc.stderr[-6000:]}"
        )
    return proc


#: Tiny budgets shared by the script tests.
TINY_PPO = [
    "--n-envs",
    "1",
    "--n-steps",
    "64",
    "--batch-size",
    "64",
    "--n-epochs",
    "1",
    "--eval-episodes",
    "2",
    "--max-cycles",
    "40",
    "--no-progress",
]
