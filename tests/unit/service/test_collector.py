"""service.http.collector: what a serving process freezes, in a process of its own (a frozen
object is never collected, so the test process must not freeze)."""

from __future__ import annotations

import json
import subprocess
import sys

FREEZE = """
import gc, json, sys
from embank.service.http.collector import SERVING_MODULES, freeze_long_lived_objects
before = len(gc.get_objects())
frozen = freeze_long_lived_objects()
print(json.dumps({
    "before": before,
    "frozen": frozen,
    "walked_after": len(gc.get_objects()),
    "imported": [name in sys.modules for name in SERVING_MODULES],
}))
"""


def test_freezing_imports_the_serving_modules_and_leaves_almost_nothing_to_walk():
    out = subprocess.run(
        [sys.executable, "-c", FREEZE], capture_output=True, text=True, check=True, timeout=120
    )
    found = json.loads(out.stdout)
    assert all(found["imported"])
    # the serving modules (scipy among them) more than double what `import embank` holds
    assert found["frozen"] > 2 * found["before"]
    # a full collection now walks only what the snippet made since: the few objects above
    assert found["walked_after"] < 100
