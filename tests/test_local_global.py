"""The resumable local/global loop (solvers.local_global): stepping, deferred local steps,
restarts, the moves criterion and its divergence stop."""
import numpy as np
import pytest

from solvers.local_global import LocalGlobal, local_global


def _contraction(target=1.0, rate=0.5):
    """x ↦ target + rate (x − target) with objective (x − target)², counting local calls."""
    calls = {"local": 0}

    def local(x):
        calls["local"] += 1
        return x.copy()

    def global_(aux):
        return target + rate * (aux - target)

    def energy(x, aux):
        return float(np.sum((x - target) ** 2))
    return local, global_, energy, calls


def test_stepping_in_pieces_equals_one_run():
    local, glob, en, _ = _contraction()
    whole = local_global(np.zeros((4, 3)), local, glob, en, iterations=12, tol=0)
    loop = LocalGlobal(np.zeros((4, 3)), local, glob, en, tol=0)
    for k in (1, 5, 6):
        loop.step(k)
    parts = loop.result()
    assert parts.iterations == whole.iterations == 12
    np.testing.assert_array_equal(parts.x, whole.x)
    assert parts.energies == whole.energies and parts.moves == whole.moves


def test_deferred_local_gives_the_same_iterates_and_saves_the_last_local_step():
    local, glob, en, calls = _contraction()
    ref = LocalGlobal(np.zeros((4, 3)), local, glob, en, tol=0)
    ref.step(3)
    n_ref = calls["local"]
    local2, glob2, en2, calls2 = _contraction()
    lazy = LocalGlobal(np.zeros((4, 3)), local2, glob2, en2, tol=0)
    lazy.step(3, defer_local=True)
    assert calls2["local"] == n_ref - 1          # the last iterate's local step is pending
    np.testing.assert_array_equal(lazy.x, ref.x)   # but its positions are there
    assert len(lazy.res.energies) == 2
    lazy.step(2, defer_local=True)
    ref.step(2)
    out, want = lazy.result(), ref.result()        # result() completes the pending step
    assert out.energies == want.energies and out.moves == want.moves
    np.testing.assert_array_equal(out.x, want.x)


def test_restart_goes_on_from_the_current_iterate_with_its_rotations():
    target = {"t": 1.0}
    calls = {"local": 0}

    def local(x):
        calls["local"] += 1
        return x.copy()

    def glob(aux):
        return target["t"] + 0.5 * (aux - target["t"])

    loop = LocalGlobal(np.zeros(3), local, glob, lambda x, a: float(np.sum((x - target["t"]) ** 2)),
                       tol=1e-8)
    loop.step(100)
    assert loop.done and loop.res.converged
    target["t"] = 2.0
    loop.restart()
    assert not loop.done
    before = calls["local"]
    loop.step(1, defer_local=True)
    assert calls["local"] == before                      # new positions with no local step
    np.testing.assert_allclose(loop.x, 1.5, atol=1e-6)    # one global step toward the new target
    loop.step(200)
    assert loop.done and loop.res.converged
    np.testing.assert_allclose(loop.x, 2.0, atol=1e-6)


def test_moves_criterion_converges_and_reports_it():
    local, glob, en, _ = _contraction()
    out = local_global(np.zeros((2, 3)), local, glob, en, iterations=100, tol=1e-3, criterion="moves",
                       scale=2.0)
    assert out.converged and "largest move" in out.reason
    assert out.moves[-1] <= 1e-3 < out.moves[-2]


def test_growing_moves_stop_as_diverging():
    local, glob, en, _ = _contraction(rate=-1.3)  # oscillates with growing amplitude
    out = local_global(np.full((2, 3), 0.5), local, glob, en, iterations=100, tol=1e-6, criterion="moves")
    assert not out.converged and "diverging" in out.reason
    assert out.iterations < 20


def test_a_time_budget_runs_at_least_one_iteration():
    local, glob, en, _ = _contraction()
    loop = LocalGlobal(np.zeros(3), local, glob, en, tol=0)
    assert loop.step(1000, seconds=0.0) == 1


def test_bad_options():
    local, glob, en, _ = _contraction()
    with pytest.raises(ValueError, match="criterion"):
        LocalGlobal(np.zeros(3), local, glob, en, criterion="steps")
    with pytest.raises(ValueError, match="acceleration"):
        LocalGlobal(np.zeros(3), local, glob, en, accelerate="fast")
