"""The compiled C library ``_raster_c`` (csrc/: rasterizer, Sun colours, photometric loss, Adam
step, the forward-only colours of evaluation renders) and the threads its calls run on.

:func:`lib` loads the shared library once (a plain C library, no Python C API: built by setup.py
into this folder, called with ``ctypes``); every kernel call passes :func:`threads` as its thread
count, which :func:`set_num_threads` and :func:`render_threads` set. The threads are the library's
own pool (csrc/threads.c): each call's work items are shared dynamically, so a call on 2 threads
is no slower than on 1 when another process takes a core, and the results are the same bytes on
any thread count. :mod:`splatrl.gs.raster`, :mod:`splatrl.gs.model` and :mod:`splatrl.gs.train`
wrap its entry points in autograd functions; :mod:`splatrl.gs.infer` calls them without autograd."""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os

import torch

_LIB = None
_THREADS = 0  # 0: follow torch.get_num_threads()


def set_num_threads(n: int) -> int:
    """Set the threads of the C rasterizer (0: follow ``torch.get_num_threads()``, the default);
    returns the previous setting."""
    global _THREADS
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError(f"set_num_threads needs an integer >= 0, got {n!r}")
    old, _THREADS = _THREADS, n
    return old


@contextlib.contextmanager
def render_threads(n: int = 0):
    """Inside the block torch's own ops run on one thread and the C rasterizer on ``n`` threads
    (0: an explicit :func:`set_num_threads` setting, else the count torch had); both are restored
    on exit. Why: per-image tensors are small, so torch's OpenMP regions cost more than they gain,
    and far more on a shared 2-core machine (80 training iterations at 128 px: 3.3 s with one torch
    thread, 8.7-29 s with two; a 5000-Gaussian render 14 vs 177 ms), while the rasterizer scales.
    Used by training and by every stage that renders GS models.
    """
    old_torch = torch.get_num_threads()
    old_raster = set_num_threads(n or _THREADS or old_torch)
    torch.set_num_threads(1)
    try:
        yield _THREADS
    finally:
        torch.set_num_threads(old_torch)
        set_num_threads(old_raster)


def threads() -> int:
    """The thread count each call of the C library is given: the :func:`set_num_threads`
    setting, else ``torch.get_num_threads()``."""
    return _THREADS or torch.get_num_threads()


def lib() -> ctypes.CDLL:
    """The compiled C library (built by setup.py into this package's folder), loaded once with
    the argument and result types of its entry points."""
    global _LIB
    if _LIB is None:
        here = os.path.dirname(os.path.abspath(__file__))
        found = sorted(glob.glob(os.path.join(here, "_raster_c*.so")) + glob.glob(os.path.join(here, "_raster_c*.pyd")))
        if not found:
            raise ImportError(
                f"the compiled rasterizer _raster_c is missing from {here}; build it with "
                "`pip install --no-build-isolation -e .`"
            )
        lib = ctypes.CDLL(found[0])
        p, i64, i32 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_int
        lib.gs_bin.argtypes = [i64, p, p, p, i32, i32, p, p]
        lib.gs_bin.restype = i64
        lib.gs_forward.argtypes = [i64, i32, p, p, p, p, p, p, p, i32, i32, p, p, p, i32]
        lib.gs_forward.restype = i32
        lib.gs_backward.argtypes = [i64, i32, p, p, p, p, p, p, p, i32, i32, p, p, p, p, p, p, p, p, i32]
        lib.gs_backward.restype = i32
        lib.gs_backward_fisher.argtypes = [i64, i32, p, p, p, p, p, p, p, i32, i32, p, p, p, p, p, p, i32]
        lib.gs_backward_fisher.restype = i32
        lib.gs_project_state_floats.argtypes = []
        lib.gs_project_state_floats.restype = i32
        lib.gs_project_forward.argtypes = [i64, p, p, p, p, p, p, p, p, p, p, i32]
        lib.gs_project_forward.restype = None
        lib.gs_project_backward.argtypes = [i64, p, p, p, p, p, p, p, p, p, p, p, i32]
        lib.gs_project_backward.restype = None
        lib.gs_tile_lists.argtypes = [i64, p, p, p, i32, i32, p, p, i64]
        lib.gs_tile_lists.restype = i64
        lib.gs_depth_order.argtypes = [i64, p, p, p]
        lib.gs_depth_order.restype = i64
        f32 = ctypes.c_float
        lib.gs_sun_state_floats.argtypes = []
        lib.gs_sun_state_floats.restype = i32
        lib.gs_sun_colors_forward.argtypes = [i64, p, p, p, p, p, i32, p, p, i32, i32, p, p, f32, p, p, i32]
        lib.gs_sun_colors_forward.restype = None
        lib.gs_sun_colors_backward.argtypes = [i64, i32, p, p, i32, i32, p, f32, p, p, p, p, p, p, p, p, i32]
        lib.gs_sun_colors_backward.restype = None
        lib.gs_sun_colors_fisher.argtypes = [i64, p, p, p, p, p, i32, p, p, i32, i32, p, p, f32, p, p, p, i32]
        lib.gs_sun_colors_fisher.restype = None
        lib.gs_photometric_loss.argtypes = [i32, i32, p, p, p, i32, f32, p, p, p, i32]
        lib.gs_photometric_loss.restype = i32
        lib.gs_adam_step.argtypes = [i32, p, p, p, p, p, p, p, ctypes.c_double, ctypes.c_double, ctypes.c_double, i32]
        lib.gs_adam_step.restype = None
        lib.gs_infer_sun_prepare.argtypes = [i64, p, p, p, p, p, p, i32]
        lib.gs_infer_sun_prepare.restype = None
        lib.gs_infer_sun_vis.argtypes = [i64, p, i32, p, p, i32]
        lib.gs_infer_sun_vis.restype = None
        lib.gs_infer_sun_colors.argtypes = [i64, i32, p, p, p, p, p, p, i32, i32, p, p, f32, p, i32, i32, i32]
        lib.gs_infer_sun_colors.restype = None
        lib.gs_num_threads.argtypes = []
        lib.gs_num_threads.restype = i32
        _LIB = lib
    return _LIB


def num_threads() -> int:
    """Threads the C library uses for a thread count of 0: the CPUs this process may run on."""
    return int(lib().gs_num_threads())


__all__ = ["lib", "threads", "num_threads", "set_num_threads", "render_threads"]
