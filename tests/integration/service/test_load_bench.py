"""bench/load.py for a few seconds on SQLite: a real `embank serve`, 2 uploaders, 5 SSE and
5 long-poll watchers; its three checks pass and its figures add up."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
SHORT_RUN = ["--duration-s", "3", "--baseline-s", "2", "--uploaders", "2"]
FEW_WATCHERS = ["--sse", "5", "--long-polls", "5", "--databases", "sqlite"]


def test_a_short_load_run_keeps_every_acknowledged_upload_with_no_5xx():
    run = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "load.py"), *SHORT_RUN, *FEW_WATCHERS],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    out = run.stdout
    for check in ("backlog bounded", "nothing lost", "no 5xx"):
        assert f"sqlite: PASS {check}:" in out, out
    assert "FAIL" not in out, out
    kept = re.search(r"nothing lost: (\d+) of (\d+) acknowledged surveys listed, (\d+) with", out)
    assert kept and int(kept[2]) > 0 and kept[1] == kept[2] == kept[3], out
    assert "| SSE connected at the end / drops; events delivered | 5 of 5 / 0;" in out, out
    assert "| long-polls answering at the end; revisions delivered | 5 of 5;" in out, out
