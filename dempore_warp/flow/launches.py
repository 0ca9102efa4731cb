"""Recorded kernel launches, replayed: the host's cost of the device Newton's many small launches.

A ``wp.launch`` packs every argument from Python each time (a generic kernel, ``dtype=Any``,
also resolves its overload), which at ~60 launches a step outside the CUDA graphs makes the
host, not the GPU, the bound of an implicit step on a large network. ``Launches`` records each
(kernel, dim, block, arrays) once as Warp's ``Launch`` (``record_cmd=True``) and replays it,
setting only the scalar arguments that may change (dt, a line-search factor): several times
cheaper a launch (docs/numerics.md §7). The arrays must stay the same objects (the
cache keeps references to them, so their ids stay unique); a kernel launched on other arrays
gets its own record.
"""

from __future__ import annotations

import warp as wp


class Launches:
    """``launch(kernel, dim, args)`` and ``tiled(kernel, n, args, block)`` on one device, from
    records; ``args``: inputs and outputs in the kernel's order."""

    def __init__(self, device):
        self.device = wp.get_device(device)
        self._records = {}

    def launch(self, kernel, dim, args, block_dim=None):
        key = (
            kernel,
            dim if isinstance(dim, int) else tuple(dim),
            block_dim,
            tuple(id(a) if isinstance(a, wp.array) else None for a in args),
        )
        rec = self._records.get(key)
        if rec is None:
            cmd = wp.launch(kernel, dim, inputs=list(args), device=self.device, record_cmd=True, block_dim=block_dim)
            scalars = [i for i, a in enumerate(args) if not isinstance(a, wp.array)]
            self._records[key] = (cmd, scalars, list(args))  # the arrays kept alive: their ids stay theirs
        else:
            cmd, scalars, _ = rec
            for i in scalars:
                cmd.set_param_at_index(i, args[i])
        cmd.launch()

    def tiled(self, kernel, n, args, block):
        """A tile kernel over n rows in blocks of ``block`` threads (dim [blocks, block])."""
        self.launch(kernel, (max((n + block - 1) // block, 1), block), args, block_dim=block)
