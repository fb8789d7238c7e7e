"""A run's time series on disk: Parquet by default, CSV on request, both read back exactly
by read_timeseries; and a run and its save import neither pandas nor scipy, nor
matplotlib without plots.

The reference is the result in memory: both writers store each double so that it reads
back bit for bit (Parquet as raw IEEE doubles, Arrow's CSV as the shortest decimal that
round-trips), so the comparisons are exact. The Parquet writer is our own and the reader
pyarrow's (tests/test_parquet.py tests the writer on its own).
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from itsense_cosim import simulate
from itsense_cosim.errors import ParameterError
from itsense_cosim.scenarios.results import TIMESERIES_FILES, SimulationResult, read_timeseries


@pytest.fixture(scope="module")
def run():
    return simulate("cylinder_38mm", duration=0.3, progress=False)


@pytest.mark.parametrize("csv", [False, True])
def test_the_time_series_reads_back_exactly(run, tmp_path, csv):
    written = run.save(tmp_path, plots=False, csv=csv)
    assert written["timeseries"] == tmp_path / TIMESERIES_FILES["csv" if csv else "parquet"]
    assert [p.name for p in tmp_path.glob("timeseries.*")] == [written["timeseries"].name]
    frame, units = read_timeseries(tmp_path)
    assert list(frame.columns) == list(run.columns) and len(frame) == 300
    for name, values in run.columns.items():
        np.testing.assert_array_equal(frame[name].to_numpy(), values, err_msg=name)
    assert units == {name: run.units.get(name, "1") for name in run.columns}
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def test_the_csv_header_names_the_units(run, tmp_path):
    run.save(tmp_path, plots=False, csv=True)
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[0] == '"time [s]"' and '"true_normal_force [N]"' in header


def test_the_dataframe_is_the_columns(run):
    """The DataFrame, made on first use, holds the columns the metrics and files read."""
    frame = run.timeseries
    assert frame is run.to_pandas() and list(frame.columns) == list(run.columns)
    np.testing.assert_array_equal(frame.to_numpy(), np.column_stack(list(run.columns.values())))
    again = SimulationResult(frame, run.units, run.summary, run.scenario)
    assert again.timeseries is frame and again.estimates.empty


def test_the_estimates_file_is_the_estimates(run, tmp_path):
    """estimates.csv, written without pandas, reads back as the estimates' DataFrame to the
    9 significant digits it keeps."""
    import pandas as pd

    written = run.save(tmp_path, plots=False)
    back, want = pd.read_csv(written["estimates"]), run.estimates
    assert list(back.columns) == ["step", "time", "method", "radius"] and len(back) == len(want)
    assert back["step"].tolist() == want["step"].tolist()
    assert back["method"].tolist() == want["method"].tolist()
    for name in ("time", "radius"):
        np.testing.assert_allclose(back[name], want[name], rtol=1e-8, atol=0)


def test_the_estimates_are_made_when_first_read_and_before_a_pickle():
    """A run leaves its estimates' history to be made from the estimators when first read;
    a pickled result (a sweep's worker, the plot process) carries the history itself, equal
    to what the run reads, and not the estimators that make it."""
    import pickle

    from itsense_cosim.scenarios.loop import build_loop
    from itsense_cosim.scenarios.runner import run_loop
    from itsense_cosim.scenarios.scenario import load_scenario

    fresh = run_loop(build_loop(load_scenario("cylinder_38mm", ["duration=0.6"])))
    assert fresh._estimate_source is not None
    back = pickle.loads(pickle.dumps(fresh))
    assert back._estimate_source is None
    made = back._estimate_columns
    assert set(made) == {"step", "time", "method", "radius"} and len(made["step"])
    for name, values in fresh._estimate_columns.items():
        np.testing.assert_array_equal(made[name], values, err_msg=name)


def test_missing_or_unknown_time_series_are_named(tmp_path):
    with pytest.raises(ParameterError, match="no time series in this folder; expected "
                                             "timeseries.parquet or timeseries.csv"):
        read_timeseries(tmp_path)
    (tmp_path / "t.txt").write_text("time\n0\n")
    with pytest.raises(ParameterError, match=r"t.txt: expected a time series as \.parquet"):
        read_timeseries(tmp_path / "t.txt")


@pytest.mark.parametrize(("plots", "unused"), [
    (False, {"matplotlib", "pandas", "pyarrow", "scipy", "numpy.ma"}),
    (True, {"pandas", "pyarrow", "scipy"})])
def test_a_run_and_its_save_import_only_what_they_use(tmp_path, plots, unused):
    """Without plots no pandas, pyarrow (the Parquet file has a writer of its own), scipy,
    matplotlib or numpy.ma (np.median's first call imports it); with them matplotlib only."""
    code = ("import json, sys; from itsense_cosim import simulate; "
            f"simulate('cylinder_38mm', duration=0.6, progress=False).save({str(tmp_path)!r}, "
            f"plots={plots}); print(json.dumps(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True).stdout
    imported = set(json.loads(out))
    assert not unused & imported and ("matplotlib" in imported) == plots
    assert (tmp_path / "normal_force.png").exists() == plots


def test_run_csv_writes_the_csv_instead(tmp_path):
    """``itsense-cosim run --csv``, through a subprocess as a user runs it."""
    done = subprocess.run([sys.executable, "-m", "itsense_cosim", "run", "cylinder_38mm",
                           "--set", "duration=0.2", "--out", str(tmp_path), "--no-plots",
                           "--quiet", "--csv"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert not (tmp_path / "timeseries.parquet").exists()
    frame, units = read_timeseries(tmp_path / "timeseries.csv")
    assert len(frame) == 200 and units["true_normal_force"] == "N"


def test_the_files_get_the_umasks_permissions(run, tmp_path):
    """Written through an owner-only temporary file, renamed with what open() would give."""
    import os

    mask = os.umask(0o22)
    os.umask(mask)
    written = run.save(tmp_path, plots=False)
    for path in written.values():
        assert path.stat().st_mode & 0o777 == 0o666 & ~mask, path


def test_save_plots_draws_the_plots_named(run, tmp_path):
    """Only those, in the order given; an unknown name is named before anything is drawn."""
    assert run.save_plots(tmp_path, ["slip_speed", "contacts"]) == {
        "slip_speed": tmp_path / "slip_speed.png", "contacts": tmp_path / "contacts.png"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["contacts.png", "slip_speed.png"]
    with pytest.raises(ParameterError, match="unknown plot 'force'; expected one of "
                                             "contacts, normal_force, slip_speed, estimates"):
        run.save_plots(tmp_path / "other", ["contacts", "force"])
    assert not (tmp_path / "other").exists()
