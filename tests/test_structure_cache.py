"""The built structures' cache (:mod:`itsense_cosim.compiled.structures`): a builder runs
once per key, a changed model (source or structural argument) misses, a damaged file is
built anew, and a loop loaded from the cache runs exactly as one built from scratch.

The references: the builder's own result for the values, and for the loop a run in a
fresh process whose cache held nothing, which a second fresh process must equal bit for
bit (the same compiled libraries on the same numbers).
"""

import json
import subprocess
import sys
import warnings

import casadi as ca
import numpy as np
import pytest

import itsense_cosim.compiled.structures as structures
from itsense_cosim.compiled import has_compiler
from itsense_cosim.compiled.structures import stored, structure_key


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ITSENSE_CACHE", str(tmp_path))
    return tmp_path


def _counting(name="test"):
    """A stored builder of an SX Function of its gain, and the list of gains it built."""
    calls = []

    @stored(name)
    def build(gain):
        calls.append(gain)
        x = ca.SX.sym("x", 2)
        return {"gain": gain, "fn": ca.Function("f", [x], [gain * ca.sin(x)]), "x": x}

    return build, calls


def _files(cache):
    """Every file in the cache folder, temporary ones (dot-named) included."""
    return sorted(p.name for p in cache.iterdir() if p.is_file())


def test_a_second_call_loads_what_the_first_built(cache):
    build, calls = _counting()
    first = build(2.0)
    again = build(2.0)
    assert calls == [2.0]
    assert again["gain"] == 2.0 and again["fn"] is not first["fn"]
    arg = np.array([0.3, -1.2])
    assert np.array_equal(np.asarray(again["fn"](arg)), np.asarray(first["fn"](arg)))
    assert again["x"].shape == (2, 1)  # an SX expression comes back too
    assert len(_files(cache)) == 1


def test_a_changed_argument_or_source_misses(cache, monkeypatch):
    build, calls = _counting()
    build(2.0)
    build(np.nextafter(2.0, 3.0))  # a structural input changed by one ulp
    monkeypatch.setattr(structures, "source_digest", lambda: "an edited model")
    build(2.0)
    assert calls == [2.0, np.nextafter(2.0, 3.0), 2.0]
    assert len(_files(cache)) == 3


def test_the_key_covers_casadi_and_refuses_addresses(monkeypatch):
    key = structure_key("test", (1.0, "sphere"))
    assert key == structure_key("test", (1.0, "sphere")) != structure_key("other", (1.0, "sphere"))
    monkeypatch.setattr(structures.ca, "__version__", "0.0.0")
    assert structure_key("test", (1.0, "sphere")) != key
    assert structure_key("test", (object(),)) is None


def test_an_argument_without_a_value_repr_is_built_every_time(cache):
    calls = []

    @stored("test")
    def build(thing):
        calls.append(thing)
        return 1

    thing = object()
    assert build(thing) == build(thing) == 1
    assert len(calls) == 2 and _files(cache) == []


@pytest.mark.parametrize("damage", [b"", b"not a pickle", None])
def test_a_damaged_file_is_built_anew_and_replaced(cache, damage):
    build, calls = _counting()
    build(2.0)
    (path,) = cache.glob("structure_*")
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2] if damage is None else damage)
    assert build(2.0)["gain"] == 2.0
    assert build(2.0)["gain"] == 2.0
    assert calls == [2.0, 2.0]  # rebuilt once, then read from the replaced file
    assert path.read_bytes() == data


def test_a_value_that_cannot_be_pickled_warns_and_is_returned(cache):
    @stored("test")
    def build(gain):
        return lambda: gain

    with pytest.warns(RuntimeWarning, match="structure cache"):
        value = build(2.0)
    assert value() == 2.0 and _files(cache) == []


def test_an_unwritable_folder_only_warns(cache, monkeypatch):
    build, calls = _counting()

    def refuse(self, data):
        raise PermissionError("read-only")

    monkeypatch.setattr(structures.Path, "write_bytes", refuse)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert build(2.0)["gain"] == 2.0
    assert any("structure cache" in str(w.message) for w in caught)


_RUN = """
import json
import numpy as np
from itsense_cosim import simulate
result = simulate("cylinder_38mm", progress=False, duration=0.3)
print(json.dumps({k: np.asarray(v).tolist() for k, v in result.columns.items()}))
"""


@pytest.mark.skipif(not has_compiler(), reason="needs a C compiler")
def test_a_loop_loaded_from_the_cache_runs_as_one_built_from_scratch(cache):
    """The first process builds everything into an empty cache; the second loads the
    finger, the loop, its estimator stage and the step's outline, and must give the same
    time series to the last bit."""
    def run():
        out = subprocess.run([sys.executable, "-c", _RUN], check=True, capture_output=True,
                             text=True)
        return json.loads(out.stdout)

    cold = run()
    written = _files(cache)
    assert {name.split("_")[1] for name in written} >= {"finger", "loop", "estimator",
                                                         "run"}
    warm = run()
    assert _files(cache) == written  # nothing built again
    assert cold.keys() == warm.keys()
    for name in cold:
        assert np.array_equal(np.asarray(cold[name]), np.asarray(warm[name]),
                              equal_nan=True), name
