"""Batches drawn one step ahead in a background thread, so that the sampler's gathers run beside the
gradient step instead of before it.

TorchRL's ``ReplayBuffer(prefetch=N)`` does this for the buffer's own ``sample()``, but
:class:`~torchrl_domino.data.ContextBatchSampler` reads the storage itself (its draws fit no TorchRL
sampler), so it gets its own thread here. The draws stay those of an unprefetched loop, in the same
order: one thread calls ``sample`` exactly ``count`` times in a row, and nothing else draws from the
sampler's generator meanwhile, so a seed gives the same batches, and a checkpoint taken after the loop
holds the same generator state, prefetched or not.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterator

from tensordict import TensorDictBase

__all__ = ["PrefetchedBatches"]


class PrefetchedBatches:
    """Exactly ``count`` results of ``sample()``, drawn in a background thread up to ``depth`` ahead.

    Iterate once, with nothing else writing to the buffer or drawing from the sampler's generator until
    the iteration ends (an iteration's gradient steps: the buffer changes only between them). An
    exception in ``sample`` is raised by the iteration, at the batch it would have been. Leaving the loop
    early (``break``, an exception in the step) stops the thread; the generator has then advanced by
    the batches already drawn, up to ``depth`` more than were used.

    Args:
        sample: draws one batch (``ContextBatchSampler.sample``).
        count: how many batches.
        depth: how many batches may wait ready (1: the next step's).
    """

    def __init__(self, sample: Callable[[], TensorDictBase], count: int, depth: int = 1) -> None:
        if count < 0 or depth < 1:
            raise ValueError(f"count={count} must be >= 0 and depth={depth} >= 1")
        self.sample, self.count, self.depth = sample, count, depth

    def __iter__(self) -> Iterator[TensorDictBase]:
        if self.count == 0:
            return
        ready: queue.Queue = queue.Queue(maxsize=self.depth)
        stop = threading.Event()

        def draw() -> None:
            for _ in range(self.count):
                try:
                    item = (self.sample(), None)
                except Exception as error:  # handed to the consumer, raised there
                    item = (None, error)
                while not stop.is_set():
                    try:
                        ready.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set() or item[1] is not None:
                    return

        worker = threading.Thread(target=draw, name="PrefetchedBatches", daemon=True)
        worker.start()
        try:
            for _ in range(self.count):
                batch, error = ready.get()
                if error is not None:
                    raise error
                yield batch
        finally:
            stop.set()
            worker.join()
