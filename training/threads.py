"""One thread for a policy that acts on one observation at a time.

Torch's and XLA's thread pools only add waits to a single observation's forward pass
(with another process on the other core, a SAC step takes 15-24 ms on torch's pool and
0.3 ms on one thread), and they make results depend on the thread count.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

__all__ = ["one_torch_thread"]


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """torch on one intra-op thread within, the process's count restored after (torch is
    imported here: the ``train`` extra)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
