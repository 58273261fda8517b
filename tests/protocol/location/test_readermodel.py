"""One reader over a fixed set of tags, with the interference paper's single-user physics."""

from __future__ import annotations

import numpy as np

from roomsense.protocol.location.readermodel import ReaderModel


def test_reader_model_reads_within_its_range_strongest_first() -> None:
    xs, ys = np.meshgrid(np.arange(0.0, 11.0), np.arange(0.0, 11.0))
    tags = np.column_stack([xs.ravel(), ys.ravel()])
    reader = ReaderModel(tags, read_range=3.0, fading_var_db=0.0, doi=0.0, miss=0.0, seed=1)
    index, rss = reader.read((5.0, 5.0))
    distance = np.hypot(tags[index, 0] - 5.0, tags[index, 1] - 5.0)
    assert len(index) == int((np.hypot(tags[:, 0] - 5, tags[:, 1] - 5) <= 3.0).sum())
    assert (distance <= 3.0).all()
    assert (np.diff(rss) <= 0).all()
