"""The compiled libraries' cache: keyed by what the C is made from, so that a warm cache
loads a library without generating its C, and a changed model misses it.

The references: CasADi's virtual machine for the numbers of every library loaded, and the
Function's serialisation, built twice in fresh processes, for the key's determinism.
"""

import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

import itsense_cosim.compiled.codegen as codegen
import itsense_cosim.compiled.lanes as lanes_module
from itsense_cosim.compiled import Lanes, compiled, function_key

pytestmark = pytest.mark.skipif(not codegen.has_compiler(), reason="needs a C compiler")


def _step(gain: float) -> ca.Function:
    """A small step ``(x, u, p) -> (x_next, y)`` whose C depends on ``gain``."""
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p")
    return ca.Function("cache_step", [x, u, p],
                       [ca.vertcat(x[1], gain * ca.sin(x[0]) + p * u), x[0:1]],
                       ["x", "u", "p"], ["x_next", "y"])


def _run(lanes: Lanes, step: ca.Function):
    """The lanes' outputs over 5 periods, and CasADi's virtual machine's."""
    x0, u, p = np.array([[0.3], [0.1]]), np.linspace(0, 1, 5).reshape(5, 1, 1), np.ones((1, 1))
    xs, ys = lanes(x0, u, p)
    want = step.mapaccum(5)(x0[:, 0], u[:, 0, 0], p[:, 0])
    return xs[:, :, 0].T, np.asarray(want[0])


def _no_source(*args, **kwargs):
    raise AssertionError("the C was generated although its library is in the cache")


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ITSENSE_CACHE", str(tmp_path))
    return tmp_path


def test_a_warm_cache_loads_lanes_without_generating_their_c(cache, monkeypatch):
    step = _step(2.0)
    got, want = _run(Lanes(step, 1), step)
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=0)
    monkeypatch.setattr(lanes_module, "lane_source", _no_source)
    got, want = _run(Lanes(_step(2.0), 1), step)  # the same model, built again
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=0)
    assert len(list(cache.glob("cache_step_lane_*.so"))) == 1


def test_a_changed_model_misses_the_cache(cache):
    """A gain changed by one ulp is a new library, computing the new model's numbers."""
    first, changed = _step(2.0), _step(np.nextafter(2.0, 3.0))
    assert function_key(first) != function_key(changed)
    Lanes(first, 1)
    got, want = _run(Lanes(changed, 1), changed)
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=0)
    assert len(list(cache.glob("cache_step_lane_*.so"))) == 2


def test_the_key_depends_on_the_lanes_and_the_parts(cache):
    step = _step(2.0)
    assert function_key(step, 1) != function_key(step, 8) != function_key(step)
    Lanes(step, 1)
    Lanes(step, 8)
    assert len(list(cache.glob("cache_step_lane*.so"))) == 2


def test_a_warm_cache_compiles_a_function_without_casadis_code_generation(cache, monkeypatch):
    x = ca.SX.sym("x", 3)
    fn = ca.Function("cache_fn", [x], [ca.sumsqr(x) * ca.exp(x[0])])
    arg = np.array([0.2, -1.0, 3.0])
    first = float(compiled(fn)(arg))
    monkeypatch.setattr(codegen.ca, "CodeGenerator", _no_source)
    again = compiled(ca.Function("cache_fn", [x], [ca.sumsqr(x) * ca.exp(x[0])]))
    assert float(again(arg)) == first == pytest.approx(float(fn(arg)), rel=1e-15)


def test_the_key_is_the_same_in_a_fresh_process():
    """A Function built alike in two processes serialises alike (no addresses or counters),
    an MX graph calling an SX Function included."""
    code = """
import casadi as ca
from itsense_cosim.compiled import function_key
x = ca.SX.sym("x", 2)
inner = ca.Function("inner", [x], [ca.sin(x) * 3.0])
y = ca.MX.sym("y", 2)
outer = ca.Function("outer", [y], [inner(inner(y)) + y])
print(function_key(outer, 8))
"""
    keys = {subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                           text=True).stdout.strip() for _ in range(2)}
    assert len(keys) == 1 and len(next(iter(keys))) == 64
