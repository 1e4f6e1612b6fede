"""One thread per BLAS call in the processes that run the ``ppo`` learner's batched arithmetic.

On these 2-core machines OpenBLAS splits a (128, 64) x (64, 64) product over two threads and, with
the other core busy (another process of the swarm), waits for it: measured 8 ms for a product that
takes 33 us on one thread. Every process of a swarm already keeps torch to one thread for the same
reason (:func:`agent.learners.make_learner`); this does the same for numpy's BLAS.
"""

from __future__ import annotations

_done = False


def single_blas_thread() -> None:
    """Limit the process's BLAS libraries to one thread (once; its children inherit the setting)."""
    global _done
    if _done:
        return
    from threadpoolctl import threadpool_limits

    threadpool_limits(1, user_api="blas")
    _done = True
