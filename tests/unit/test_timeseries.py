"""The time series CSV: the batched writer gives the bytes of one ``csv.writer.writerow`` per row."""

import csv
import math

import numpy as np

from rov_hil.runtime.timeseries import TimeseriesRecorder, read_csv


def _row_by_row(rec: TimeseriesRecorder, path) -> None:
    """The plain route: one writerow per row, NaN as an empty field, every other value its repr."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(rec.cols)
        for row in rec.data[: rec.n]:
            w.writerow(["" if math.isnan(v) else repr(float(v)) for v in row])


def test_csv_bytes_equal_the_row_by_row_writer(tmp_path, rng):
    n = 2 * TimeseriesRecorder._CSV_BLOCK + 17  # several blocks and a partial one
    rec = TimeseriesRecorder(n + 5)
    rec.data[:n] = rng.normal(0, 10, (n, len(rec.cols)))
    rec.data[::7, 3] = np.nan
    rec.data[:, 20:23] = np.nan  # empty columns (a non-adaptive controller's ρ̂)
    rec.data[5, 5], rec.data[6, 6], rec.data[7, 7], rec.data[8, 8] = np.inf, -0.0, 1e300, 5e-324
    rec.n = n  # the unwritten rows past n stay out
    rec.write_csv(tmp_path / "new.csv")
    _row_by_row(rec, tmp_path / "old.csv")
    assert (tmp_path / "new.csv").read_bytes() == (tmp_path / "old.csv").read_bytes()
    back = read_csv(tmp_path / "new.csv")
    np.testing.assert_array_equal(back["t"], rec.data[:n, 0])
    assert len(back["t"]) == n
