"""One BLAS thread per process: the control loop's linear algebra is small and latency-bound.

The MPC's real-time iteration solves KKT systems of about 60-100 unknowns and forms
``J J'`` products of that size on every control tick. A multi-threaded BLAS (NumPy's bundled
OpenBLAS starts one thread per core) gains nothing at that size and loses a great deal as
soon as another process has a core: its threads spin-wait for one another. Measured on the
2-core machine (22 Dec 2026):

* a build on the other core, CMU 08_06, double support, two steps, lockstep: MPC solve p50
  7.1 ms, 41 of 90 ticks over the 10 ms period, real-time factor 0.20 with OpenBLAS' default
  2 threads; p50 1.6 ms, no deadline missed, factor 3.1 with one thread;
* one Gauss-Newton step of the real-time iteration (50 recorded steps of CMU 02_01 replayed,
  the two settings alternated in one process): 732 against 721 us with the other core idle,
  402 against 1081 us with one busy process on it.

The launch file already starts every node with ``OPENBLAS_NUM_THREADS=1``
(``gait_bringup``'s ``SINGLE_THREADED``); this covers the other ways in: ``gait-sim run`` and
``batch`` (the in-process runtime), ``gait-sim bench`` and ``ros2 run``.

``limit_blas_threads`` sets the limit, through ``threadpoolctl``, for every BLAS library loaded
in the process when it is called; the nodes that run the loop (MPC, plant) call it in their
constructors, after NumPy is loaded, and ``gait-sim bench`` before it measures. It is a
process-wide setting, as ``OPENBLAS_NUM_THREADS=1`` would be; it never raises a lower limit.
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
