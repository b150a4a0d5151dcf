"""One BLAS thread per process: the control loop's linear algebra is small and latency-bound.

The MPC's real-time iteration solves KKT systems of about 60-100 unknowns and forms
``J J'`` products of that size on every control tick. A multi-threaded BLAS (NumPy's bundled
OpenBLAS starts one thread per core) gains nothing at that size and loses a great deal as
soon as another process has a core: its threads spin-wait for one another. Measured on the
2-core machine with a build running on the other core (CMU 08_06, double support, two steps,
lockstep): MPC solve p50 7.1 ms, 41 of 90 ticks over the 10 ms period, real-time factor 0.20
with OpenBLAS' default 2 threads; p50 1.6 ms, no deadline missed, factor 3.1 with one thread.

``limit_blas_threads`` sets the limit for every BLAS library loaded in the process (through
``threadpoolctl``, which also covers a BLAS loaded after NumPy's); the nodes that run the loop
(MPC, plant) and ``gait-sim`` call it once at start-up. It is a process-wide setting, as the
``OPENBLAS_NUM_THREADS`` environment variable would be, which a user may still set lower.
"""

from __future__ import annotations

from threadpoolctl import threadpool_info, threadpool_limits

CONTROL_LOOP_BLAS_THREADS = 1
"""BLAS threads for a process that runs the control loop."""


def limit_blas_threads(threads: int = CONTROL_LOOP_BLAS_THREADS) -> None:
    """Limit every loaded BLAS library of this process to ``threads`` threads (idempotent)."""
    if any(info.get('user_api') == 'blas' and info.get('num_threads', 0) > threads
           for info in threadpool_info()):
        threadpool_limits(limits=threads, user_api='blas')


def blas_threads() -> int:
    """The largest thread count of the BLAS libraries loaded in this process (0: none)."""
    return max((int(info.get('num_threads', 0)) for info in threadpool_info()
                if info.get('user_api') == 'blas'), default=0)
