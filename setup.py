"""Build of the C kernels of splatrl.gs (src/splatrl/gs/csrc: rasterizer, appearance, loss, Adam) and of
splatrl.rl (src/splatrl/rl/csrc/ppo.c: PPO's policy forward and minibatch update).

It is compiled as a plain shared library (no Python C API) that ``splatrl.gs.native`` loads with
ctypes, so the build needs only setuptools and a C compiler: no torch or numpy headers. Flags are
portable x86-64 (AVX2 + FMA), not -march=native, so a built wheel runs on any AVX2 CPU. The threads
are the library's own (csrc/threads.c, pthreads); OpenMP only as `#pragma omp simd` (-fopenmp-simd:
no OpenMP runtime is linked, so torch's libgomp is not shared).
-fno-wrapv undoes the -fwrapv of Python's own CFLAGS (which setuptools puts first): with wrapping
signed indices GCC leaves loops such as the SSIM blur's unvectorised (measured: the loss kernel
2.5 ms instead of 1.2 ms at 128x128); nothing in csrc relies on signed overflow.
"""

import platform

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

_X86 = platform.machine().lower() in ("x86_64", "amd64", "i686", "x86")
_CFLAGS = ["-O3", "-fno-wrapv", "-fopenmp-simd", "-pthread", "-std=c11", "-Wall"] + (["-mavx2", "-mfma"] if _X86 else [])


class _BuildPlainLibrary(build_ext):
    """build_ext for a ctypes library: no ``PyInit_`` export is required or looked for."""

    def get_export_symbols(self, ext):
        return []


setup(
    ext_modules=[
        Extension(
            "splatrl.gs._raster_c",
            sources=["src/splatrl/gs/csrc/raster.c", "src/splatrl/gs/csrc/appearance.c", "src/splatrl/gs/csrc/loss.c",
                     "src/splatrl/gs/csrc/adam.c", "src/splatrl/gs/csrc/threads.c", "src/splatrl/gs/csrc/infer.c"],
            depends=["src/splatrl/gs/csrc/threads.h", "src/splatrl/gs/csrc/simd.h"],  # infer.c includes appearance.c, a listed source
            extra_compile_args=_CFLAGS,
            extra_link_args=["-pthread"],
        ),
        Extension(
            "splatrl.rl._ppo_c",  # sMDP PPO's policy forward and minibatch update (ppo.implementation: c)
            sources=["src/splatrl/rl/csrc/ppo.c"],
            depends=["src/splatrl/gs/csrc/simd.h"],
            extra_compile_args=_CFLAGS,
        ),
    ],
    cmdclass={"build_ext": _BuildPlainLibrary},
)
