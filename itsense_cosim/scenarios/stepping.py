"""How runs step a scenario's compiled loop: chunks of control periods, and their sensor noise.

A leaf of the package: the runners, the exploration strategies and the design tools read it
without importing one another.
"""

import numpy as np

__all__ = ["CHUNK_PERIODS", "sensor_noise"]

CHUNK_PERIODS = 1000
"""Control periods advanced per call of the compiled loop (1 s at 1 kHz)."""


def sensor_noise(loop, n_periods: int) -> np.ndarray:
    """The sensor's standard-normal noise samples, one row of 6 per control period.

    Drawn from the scenario's seed (zeros for an ideal sensor) and padded to whole chunks,
    so every run of a scenario, native or co-simulated, draws the same sequence; the sensor
    block scales them by each axis's standard deviation.

    Parameters
    ----------
    loop : Loop
        A built loop (:class:`~itsense_cosim.scenarios.loop.Loop`): its ``noise_std`` and
        its scenario's ``sensor.seed``.
    n_periods : int
        Control periods of the run.

    Returns
    -------
    numpy.ndarray, shape (n_periods + CHUNK_PERIODS, 6)
    """
    shape = (n_periods + CHUNK_PERIODS, 6)
    if not loop.noise_std:
        return np.zeros(shape)  # drawing samples only to scale them by 0 costs run time
    rng = np.random.default_rng(loop.scenario.values["sensor"]["seed"])
    return loop.noise_std * rng.standard_normal(shape)
