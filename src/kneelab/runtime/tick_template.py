"""The template of the runtime's per-tick function, a Python module that ruff and pyflakes read:
:func:`kneelab.engine.generate.render` turns it into ``kneelab_tick_<digest>.py`` for one
controller and reference kernel (:func:`kneelab.runtime.tick.module_for`); nothing runs this
module itself (its slots hold placeholders).

Slots (lines ending in ``# slot``): ``CTRL`` (the controller kernel), ``REF`` (the reference), each
the kernel or its copy for inlining (:func:`kneelab.engine.generate.inline_copy`), imported by
module and name (:func:`kneelab.engine.generate.kernel_binding`); ``KNEE``, knee-only mode.
"""
import math

import numpy as np
from numba import njit

from kneelab.engine._core import clip
from kneelab.engine.generate import inline_copy, python_function, registered  # noqa: F401 (the slots' bindings call them)
from kneelab.runtime.supervisor import check_sample, finish

CTRL = None  # slot: the controller kernel
REF = None  # slot: the reference kernel
KNEE = False  # slot: knee-only mode


@njit(cache=True, error_model="numpy")
def tick(pc, cs, pr, sp, st, t, y1, y2, y3, y4, qa1, qa2, Tc, lim, late, out):
    kind, joint, value, action = check_sample(sp, st, t, y1, y2, y3, y4, qa1, qa2)
    n1 = np.nan
    n2 = np.nan
    if kind == 0 and st[0] == 0.0:
        r = REF(pr, t)
        t1, t2, b12, b21 = CTRL(pc, cs, t, (y1, y2, y3, y4), r, Tc, lim)
        # a non-finite command (NaN or +-inf) is a broken controller: NaN, which the supervisor
        # takes as a controller error, never clipped into a valid-looking +-lim
        if KNEE:
            n1 = 0.0
            n2 = clip(t2, lim) if math.isfinite(t2) else np.nan
        else:
            n1 = clip(t1, lim) if math.isfinite(t1) else np.nan
            n2 = clip(t2, lim) if math.isfinite(t2) else np.nan
    out[2] = n1
    out[3] = n2
    o1, o2, kind, joint, value, action = finish(sp, st, t, y1, y2, y3, y4, n1, n2, 1, late, kind, joint, value, action)
    out[0] = o1
    out[1] = o2
    return kind, joint, value, action


@njit(cache=True, error_model="numpy")
def tick_error(sp, st, t, y1, y2, y3, y4, late, out):
    out[2] = np.nan
    out[3] = np.nan
    o1, o2, kind, joint, value, action = finish(sp, st, t, y1, y2, y3, y4, np.nan, np.nan, 0, late, 0, 0, 0.0, 0)
    out[0] = o1
    out[1] = o2
    return kind, joint, value, action
