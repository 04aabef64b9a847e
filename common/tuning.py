"""Process-wide settings for compute-heavy processes: glibc's allocator and thread pools.

None of these change a result; they change how fast the same arithmetic runs.

- :func:`keep_freed_memory`: the saliency model allocates a few dozen frame-sized
  temporaries per frame. With glibc's defaults each is fresh memory from the kernel,
  and on a VM the page faults cost more than the arithmetic (docs/saliency.md). The
  saliency service and every study worker call it.
- :func:`limit_compute_threads`: a study runs one trial per core in parallel; OpenCV's
  and Mesa llvmpipe's thread pools (each sized to every core of the machine by default)
  then only contend with the other workers. A worker keeps to its share of the cores.
"""

from __future__ import annotations

import ctypes
import os

# Mesa's software rasteriser (llvmpipe) reads this when a GL context is first made.
LLVMPIPE_THREADS_ENV = "LP_NUM_THREADS"


def keep_freed_memory() -> bool:
    """Ask glibc to keep freed buffers instead of returning them to the OS at once.

    Raises the trim threshold to 256 MiB and the mmap threshold to 32 MiB, so frame-sized
    buffers are reused from the heap. Returns False where there is no glibc.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3
    return bool(
        libc.mallopt(m_trim_threshold, 256 << 20) and libc.mallopt(m_mmap_threshold, 32 << 20)
    )


def share_of_cores(workers: int, cores: int | None = None) -> int:
    """Threads a worker may use when ``workers`` run at once on ``cores`` (>= 1)."""
    cores = cores or os.cpu_count() or 1
    return max(1, cores // max(1, workers))


def limit_compute_threads(threads: int) -> None:
    """Keep OpenCV and llvmpipe (CPU rendering) of this process to ``threads`` threads.

    Call it before the process makes its first GL context: llvmpipe sizes its pool then.
    A ``LP_NUM_THREADS`` the user has set is left alone.
    """
    if threads < 1:
        raise ValueError(f"threads must be >= 1 (got {threads})")
    import cv2

    cv2.setNumThreads(threads)
    os.environ.setdefault(LLVMPIPE_THREADS_ENV, str(threads))
