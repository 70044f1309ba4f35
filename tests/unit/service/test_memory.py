"""release_free_memory gives freed heap pages back: RSS falls by about what was freed."""

from __future__ import annotations

import subprocess
import sys

import pytest

# In a fresh interpreter, so the test's own heap does not blur the figures: 2,000 blocks of
# 100 KB (below glibc's 128 KB mmap threshold, so they come from the heap), every other one
# freed while its neighbours pin the heap, so no top-of-heap trim can return them.
PROBE = """
import gc
from pathlib import Path
from embank.service.compute.memory import release_free_memory

def rss_mib():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024

blocks = [bytearray(100_000) for _ in range(2000)]
for i in range(0, len(blocks), 2):
    blocks[i] = None
gc.collect()
before = rss_mib()
released = release_free_memory()
after = rss_mib()
print(released, before, after)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/status")
def test_freed_heap_blocks_go_back_to_the_os():
    out = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, check=True
    ).stdout.split()
    released, before_mib, after_mib = out[0] == "True", float(out[1]), float(out[2])
    assert released
    freed_mib = 1000 * 100_000 / 2**20  # 95.4 MiB freed between pinned neighbours
    assert before_mib - after_mib > 0.8 * freed_mib, (before_mib, after_mib)


# Rounds of six 8 MB arrays alive at once and then freed, as a revision's arrays are: by
# default the heap top is trimmed and grown again (or blocks mapped afresh), so the rounds
# fault in a round's worth of pages again and more; with the heap kept, only the first does.
REPEATED = """
import resource, sys
import numpy as np
from embank.service.compute.memory import keep_heap_for_repeated_work

kept = keep_heap_for_repeated_work() if sys.argv[1] == "keep" else None

def one_round():
    arrays = [np.ones(1_000_000) for _ in range(6)]
    del arrays

one_round()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    one_round()
print(kept, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_kept_heap_serves_the_next_rounds_arrays_without_page_faults():
    def faults(mode: str) -> tuple[str, int]:
        out = subprocess.run(
            [sys.executable, "-c", REPEATED, mode], capture_output=True, text=True, check=True
        ).stdout.split()
        return out[0], int(out[1])

    kept, kept_faults = faults("keep")
    _, default_faults = faults("default")
    assert kept == "True"
    pages_per_round = 6 * 8_000_000 // 4096  # 11,718 pages of 4 KiB
    assert default_faults > 2 * pages_per_round  # here: about 30,000 over the ten rounds
    assert kept_faults < pages_per_round // 10
