"""The recorded launches of the device Newton (dempore_warp.flow.launches): a replay runs the
kernel on the arrays it was recorded with and the scalars it is given now."""

import numpy as np
import warp as wp

from dempore_warp.flow.launches import Launches
from dempore_warp.flow.newton_device import finite_check, launch_rows, scale_vec


def test_replay_takes_new_scalars_and_each_array_set_its_own_record():
    L = Launches("cpu")
    x = wp.array(np.arange(10.0).reshape(5, 2), dtype=wp.vec2d)
    y, z = wp.zeros(5, dtype=wp.vec2d), wp.zeros(5, dtype=wp.vec2d)
    L.launch(scale_vec, 5, [x, wp.float64(2.0), y])
    assert np.array_equal(y.numpy(), 2.0 * x.numpy())
    L.launch(scale_vec, 5, [x, wp.float64(-3.0), y])  # replayed with the new factor
    assert np.array_equal(y.numpy(), -3.0 * x.numpy())
    L.launch(scale_vec, 5, [y, wp.float64(0.5), z])  # other arrays: recorded anew, y untouched
    assert np.array_equal(z.numpy(), -1.5 * x.numpy()) and np.array_equal(y.numpy(), -3.0 * x.numpy())
    assert len(L._records) == 2


def test_tiled_reduction_sees_every_row():
    """finite_check through launch_rows: a non-finite entry in any row, first or last block."""
    L = Launches("cpu")
    for n in (1, 7, 300):
        for k in (0, n - 1):
            v = np.ones((n, 2))
            x = wp.array(v, dtype=wp.vec2d)
            bad = wp.zeros(1, dtype=wp.int32)
            launch_rows(L, finite_check, n, [n, x, bad])
            assert int(bad.numpy()[0]) == 0
            v[k, 1] = np.nan
            x.assign(v)
            launch_rows(L, finite_check, n, [n, x, bad])
            assert int(bad.numpy()[0]) == 1
