"""What a replay computed, saved as a run saves its own.

Its IT contacts, the surface reconstruction, a summary and plots."""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..files import atomic_write
from ..scenarios.results import write_summary

__all__ = ["ReplayResult"]


@dataclass
class ReplayResult:
    """The replay of a wrench log.

    Attributes
    ----------
    contacts : pandas.DataFrame
        One row per usable sample: ``time`` (s), ``contact_valid`` (1 or 0), ``reason``
        (:class:`~itsense_cosim.sensing.Reason` code; -1 for a contact whose normal force
        is at or below the contact threshold), ``sensed_normal_force`` (N),
        ``sensed_spin_torque`` (N m), ``sensor_contact_point_*`` (m), ``sensor_normal_*``
        and ``tangential_force_*`` (N) in the sensor frame, and with a pose stream
        ``sensed_contact_point_*`` (m) and ``sensed_normal_*`` in the world frame, named as
        a run names its base-frame contacts. Invalid samples hold zeros.
    units : dict
        Column name -> SI unit.
    summary : dict
        Rows read, skipped (by reason) and used, the tare, valid contacts and why the others
        are not, and the reconstruction's summary (estimated radius per method ...).
    estimates : pandas.DataFrame
        Estimated radius against exploration step per online method (may be empty).
    """

    contacts: pd.DataFrame
    units: dict
    summary: dict
    estimates: pd.DataFrame = field(default_factory=pd.DataFrame)

    def to_pandas(self) -> pd.DataFrame:
        """The contacts table."""
        return self.contacts

    def save(self, out_dir, plots: bool = True) -> dict:
        """Write the contacts, summary, estimates and plots to ``out_dir``.

        ``contacts.csv``, ``summary.json``, ``estimates.csv`` (when there are estimates)
        and, with ``plots``, PNG plots, each to a temporary file renamed once complete.

        Returns
        -------
        dict
            File kind (``contacts``, ``summary``, ``estimates``, ``contacts_plot`` ...) ->
            path written.
        """
        out = Path(out_dir)
        written = {}
        header = [f"{c} [{self.units.get(c, '1')}]" for c in self.contacts.columns]
        frame = self.contacts.set_axis(header, axis=1)
        written["contacts"] = out / "contacts.csv"
        atomic_write(written["contacts"],
                     lambda p: frame.to_csv(p, index=False))
        written["summary"] = write_summary(out / "summary.json", self.summary)
        if not self.estimates.empty:
            written["estimates"] = out / "estimates.csv"
            atomic_write(written["estimates"], lambda p: self.estimates.to_csv(
                p, index=False, float_format="%.9g"))
        for name, plot in () if not plots else (("contacts", self.plot_contacts),
                                                ("normal_force", self.plot_normal_force),
                                                ("estimates", self.plot_estimates)):
            fig = plot()
            if fig is None:
                continue
            path = written[f"{name}_plot"] = out / f"{name}.png"
            atomic_write(path, lambda p, fig=fig: fig.savefig(p, dpi=110, format="png"))
            fig.clear()
        return written

    def plot_contacts(self):
        """The valid contact centroids (mm), world frame with a pose stream, else sensor.

        In the x-y plane of a planar fit, else the plane of the two axes along which they
        spread most."""
        frame = "world" if "sensed_contact_point_x" in self.contacts else "sensor"
        prefix = "sensed_contact_point" if frame == "world" else "sensor_contact_point"
        rows = self.contacts[self.contacts["contact_valid"] > 0.5]
        points = rows[[f"{prefix}_{a}" for a in "xyz"]].to_numpy() * 1e3
        axes = [0, 1]
        if self.summary.get("fit_dimension") != 2 and len(points) > 1:
            axes = sorted(int(a) for a in np.argsort(np.std(points, axis=0))[::-1][:2])
        fig, ax = _figure()
        ax.plot(points[:, axes[0]], points[:, axes[1]], ".", ms=2, label="IT contact centroids")
        ax.set_aspect("equal", adjustable="datalim")
        _finish(ax, f"{'xyz'[axes[0]]} (mm)", f"{'xyz'[axes[1]]} (mm)",
                f"{self.summary['source']}: contact centroids ({frame} frame)")
        return fig

    def plot_normal_force(self):
        """IT normal force against time."""
        fig, ax = _figure()
        ax.plot(self.contacts["time"], self.contacts["sensed_normal_force"], lw=0.7,
                label="IT sensed")
        _finish(ax, "time (s)", "normal force (N)", f"{self.summary['source']}: normal force")
        return fig

    def plot_estimates(self):
        """Estimated radius against exploration step per online method, None without."""
        if self.estimates.empty:
            return None
        fig, ax = _figure()
        for method, group in self.estimates.groupby("method"):
            ax.plot(group["step"], group["radius"] * 1e3, lw=0.9, label=method)
        true = self.summary.get("true_radius_m")
        if true:
            ax.axhline(true * 1e3, ls="--", color="k", label="true")
            ax.set_ylim(0, 3 * true * 1e3)
        _finish(ax, "exploration step (valid contacts)", "estimated radius (mm)",
                f"{self.summary['source']}: surface reconstruction")
        return fig


def _figure():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.4), layout="constrained")
    return fig, fig.add_subplot()


def _finish(ax, xlabel: str, ylabel: str, title: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend(loc="best", fontsize=8)
