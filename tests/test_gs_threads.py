"""The C kernels' own threads (csrc/threads.c): work shared dynamically through one counter, so
the results must not depend on the thread count, on which thread ran which item (processes
competing for the cores change that), on concurrent callers, or on a fork."""

import multiprocessing
import subprocess
import sys
import threading
import time

import pytest
import torch

from synthetic_gs import teacher_views
from splatrl.gs import raster
from splatrl.gs.config import GSConfig
from splatrl.gs.native import lib as native_lib
from splatrl.gs.train import train


def _train(threads: int) -> dict:
    """Parameters after 12 iterations (every kernel: projection, tile lists, composite, Sun colours,
    loss, Adam) with a densification, on ``threads`` C threads."""
    views = teacher_views(n_views=6, size=48, n_gaussians=120, seed=1)
    cfg = dict(iterations=12, init_points=700, densify_from=4, densify_interval=4, densify_until=9,
               sh_degree_interval=3, log_interval=6, backend="cpu", threads=threads)
    model, curve = train(views, GSConfig.default(**cfg), seed=3, progress=False)
    return {**{k: p.detach().clone() for k, p in model.named_parameters()}, "loss": torch.tensor(curve["loss"].tolist())}


def _assert_same(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for k in a:
        assert torch.equal(a[k], b[k]), k


@pytest.fixture(scope="module")
def one_thread():
    return _train(1)


@pytest.mark.parametrize("threads", [2, 3, 7])  # 7: more threads than cores, items claimed in any order
def test_training_is_bit_identical_on_any_thread_count(one_thread, threads):
    _assert_same(_train(threads), one_thread)


def test_training_beside_busy_processes_is_bit_identical(one_thread):
    """Busy loops on every core deschedule the workers at random points: other threads then claim
    their items, which must change nothing."""
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        time.sleep(0.3)  # spinning by now
        got = _train(2)
    finally:
        for p in busy:
            p.kill()
            p.wait()
    _assert_same(got, one_thread)


def _render(seed: int = 0) -> list:
    """A rasterize forward and backward on 3 threads: image and every gradient."""
    g = torch.Generator().manual_seed(seed)
    n = 3000
    params = [torch.randn(n, 3, generator=g) * 0.5, torch.randn(n, 4, generator=g),
              torch.exp(torch.randn(n, 3, generator=g) * 0.5 - 3.0), torch.rand(n, generator=g) * 0.9 + 0.05,
              torch.rand(n, 3, generator=g)]
    from splatrl.render.camera import look_at

    viewmat, K = look_at([0.3, -0.9, 0.4], 3.0, 1.0, 96, 80)
    ps = [p.requires_grad_(True) for p in params]
    with raster.render_threads(3):
        out = raster.rasterize(*ps, viewmat, K, 96, 80, backend="cpu", depth=False)
        (out["rgb"] * torch.linspace(0.2, 1.0, 96 * 80 * 3).reshape(80, 96, 3)).sum().backward()
    return [out["rgb"].detach()] + [p.grad for p in ps]


def _render_in_child(conn) -> None:
    torch.set_num_threads(1)  # torch's own OpenMP pool is not fork-safe (its team barrier hangs)
    conn.send([t.numpy() for t in _render()])
    conn.close()


def test_concurrent_callers_get_the_single_caller_results():
    """ctypes releases the GIL, so two Python threads can be inside the library at once: the second
    caller runs its items itself; both must get what one caller alone gets."""
    ref = _render()
    got = [None] * 4

    def work(i):
        got[i] = _render()

    ts = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    for res in got:
        for a, b in zip(res, ref):
            assert torch.equal(a, b)


@pytest.mark.skipif(sys.platform != "linux", reason="fork start method")
def test_a_forked_child_renders_with_its_own_threads():
    """The parent's workers do not exist in a forked child: the child starts its own and gets the
    parent's results (and does not hang on workers that are gone)."""
    ref = _render()  # the parent's pool is started
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe()
    p = ctx.Process(target=_render_in_child, args=(child,))
    p.start()
    try:
        assert parent.poll(120), "the forked child did not answer"
        got = parent.recv()
        p.join(30)
        assert p.exitcode == 0
    finally:
        if p.is_alive():
            p.kill()
            p.join()
    for a, b in zip(got, ref):
        assert torch.equal(torch.from_numpy(a), b)


def test_default_thread_count_is_the_cpus_this_process_may_use():
    import os

    assert native_lib().gs_num_threads() == len(os.sched_getaffinity(0))
