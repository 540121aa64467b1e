"""fdid.learn.allocator: training keeps freed memory in the heap instead of giving it back to the
kernel and faulting it in again at the next step."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(
    platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc only"
)

# malloc and free a 48 MiB block (above glibc's largest dynamic mmap threshold, 32 MiB) and print
# whether it was mmap'ed, and how much heap the process still holds after the free (mallinfo2)
PROBE = """
import ctypes, sys
from fdid.learn.allocator import keep_freed_memory

class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL(None)
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
libc.mallinfo2.restype = Info
ok = keep_freed_memory() if sys.argv[1] == "tuned" else True
before = libc.mallinfo2().hblks
p = libc.malloc(48 << 20)
ctypes.memset(p, 1, 48 << 20)
mapped = libc.mallinfo2().hblks - before
libc.free(p)
print(int(ok), mapped, libc.mallinfo2().arena >> 20)
"""


def _probe(mode: str) -> tuple[bool, int, int]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True
    ).stdout.split()
    return out[0] == "1", int(out[1]), int(out[2])


def test_large_blocks_stay_in_the_heap_after_free() -> None:
    ok, mapped, kept_mib = _probe("tuned")
    assert ok, "mallopt refused a setting on glibc"
    assert mapped == 0, "a 48 MiB block was still mmap'ed"
    assert kept_mib >= 48, f"the heap gave the freed block back ({kept_mib} MiB kept)"


def test_by_default_glibc_maps_and_unmaps_large_blocks() -> None:
    """The control: what the tuning changes (so the test above can fail)."""
    _, mapped, kept_mib = _probe("default")
    assert mapped == 1
    assert kept_mib < 48
