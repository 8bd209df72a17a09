"""Worker processes of a parallel fit end when the fit's process dies (issue 10: after
``kill -9`` of the parent with ``--n-jobs 2`` the workers kept computing for >= 8 s)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Set

import pytest
from counting_degrader import read_counts

TESTS_DIR = Path(__file__).resolve().parent

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc (Linux)")

_PARALLEL_FIT = """
import sys
sys.path.insert(0, {tests!r})
from conftest import TINY_ENV, random_demos, tiny_learner
from counting_degrader import CountingDegrader

if __name__ == "__main__":
    demos = random_demos(TINY_ENV, 2, seed=100)
    # levels >= 1 wait at a gate that never opens: a level that runs until killed
    deg = CountingDegrader(counter={counter!r}, gate={gate!r})
    tiny_learner(0, n_jobs=2).fit(demos, TINY_ENV, degrader=deg)
    print("FINISHED")
"""


def _stat(pid: int) -> tuple:
    """(state, parent pid) of a process, or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[1])


def _children(pid: int) -> Set[int]:
    out = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            st = _stat(int(entry))
            if st is not None and st[1] == pid:
                out.add(int(entry))
    return out


def _alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != "Z"  # a zombie has exited (only its entry waits to be reaped)


def test_workers_exit_when_the_parent_is_killed(tmp_path):
    counter, gate = tmp_path / "count.txt", tmp_path / "gate-never-opens"
    script = tmp_path / "fit.py"
    script.write_text(_PARALLEL_FIT.format(tests=str(TESTS_DIR), counter=str(counter), gate=str(gate)))
    proc = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    workers: Set[int] = set()
    try:
        # a guard against a hang, not a timing: the two levels start in seconds alone, but
        # one CI run beside other fits on 2 cores took more than 120 s to get there
        deadline = time.monotonic() + 900
        # both workers are inside a level: level 0 trains AIRL, level 1 waits at the gate
        while set(read_counts(str(counter))) != {0, 1}:
            assert proc.poll() is None, proc.communicate()[1].decode()[-3000:]
            assert time.monotonic() < deadline, "the levels did not start in time"
            time.sleep(0.05)
        workers = {p for p in _children(proc.pid) if "spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace")}
        assert len(workers) == 2, workers
        os.kill(proc.pid, signal.SIGKILL)  # the parent only, not its process group
        proc.wait(timeout=10)
        killed_at = time.monotonic()
        while any(_alive(p) for p in workers) and time.monotonic() - killed_at < 5.0:
            time.sleep(0.05)
        alive = [p for p in workers if _alive(p)]
        assert not alive, f"workers {alive} still run 5 s after their parent was killed"
        assert time.monotonic() - killed_at < 5.0
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # clean up whatever is left, pass or fail
        except ProcessLookupError:
            pass
        proc.communicate()
