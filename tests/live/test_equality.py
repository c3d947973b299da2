"""Live frame by frame == the batch engine in causal mode, on the same tracks."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from stylepredict.engine.features import EngineParams, run_engine
from stylepredict.engine.styles import STYLES
from stylepredict.live import LiveParams, Session
from stylepredict.live.replay import tracks_frames
from stylepredict.live.synthetic import ring_traffic

TOL = 1e-12  # measured here: every column equal to the last bit (the same dot products)


def live_table(tracks: pl.DataFrame, params: EngineParams, rate: float) -> pl.DataFrame:
    session = Session(LiveParams(engine=params, rate=rate, forget_after_s=1e9))
    rows = []
    for f in tracks_frames(tracks):
        for b in session.push(f):
            row = {
                "agent_id": b.agent_id,
                "frame": b.frame,
                "closeness": b.closeness,
                "degree": b.degree,
                "closeness_fit": b.closeness_fit,
                "closeness_d1": b.closeness_d1,
                "closeness_d2": b.closeness_d2,
                "degree_fit": b.degree_fit,
                "degree_d1": b.degree_d1,
                "degree_d2": b.degree_d2,
            }
            for s in STYLES:
                row[f"sle_{s}"] = b.sle[s]
                row[f"sie_{s}"] = b.sie[s]
            rows.append(row)
    return pl.DataFrame(rows).sort("agent_id", "frame")


def batch_table(tracks: pl.DataFrame, params: EngineParams) -> pl.DataFrame:
    res = run_engine(tracks, params, causal=True)
    poly = res.polynomials.select(
        "agent_id", "frame", pl.col("closeness"), pl.col("degree").cast(pl.Float64),
        "closeness_fit", "closeness_d1", "closeness_d2", "degree_fit", "degree_d1", "degree_d2",
    )  # fmt: skip
    styles = res.styles.drop("episode_id", "t")
    return poly.join(styles, on=["agent_id", "frame"]).sort("agent_id", "frame")


@pytest.mark.parametrize(
    ("seed", "params"),
    [
        (0, EngineParams()),
        (1, EngineParams(radius=35.0, window=9, degree=3, alpha=0.5)),
        (2, EngineParams(window=21, sharpness_tol=0.0)),
        (4, EngineParams(basis="raw", window=7)),
    ],
)
def test_live_equals_batch_causal(seed: int, params: EngineParams) -> None:
    tracks = ring_traffic(n_agents=24, duration_s=40.0, seed=seed)
    live = live_table(tracks, params, 10.0)
    batch = batch_table(tracks, params)
    assert live.height == batch.height == tracks.height
    assert live["agent_id"].to_list() == batch["agent_id"].to_list()
    assert live["frame"].to_list() == batch["frame"].to_list()
    for col in batch.columns[2:]:
        a, b = live[col].to_numpy(), batch[col].to_numpy()
        assert np.allclose(a, b, rtol=TOL, atol=TOL), (col, np.max(np.abs(a - b)))
    # the scene exercises what it should: degree grows, weaving points are kept
    assert batch["degree"].max() > 3
    if params.basis == "scaled":
        assert (batch["sie_weaving"] > 0).sum() > 5


def test_causal_differs_from_centred_and_ignores_the_future() -> None:
    """A causal value at frame f does not change when frames after f are cut off."""
    tracks = ring_traffic(n_agents=16, duration_s=30.0, seed=3)
    full = batch_table(tracks, EngineParams())
    cut = batch_table(tracks.filter(pl.col("frame") <= 150), EngineParams())
    head = full.filter(pl.col("frame") <= 150)
    for col in ("closeness_fit", "closeness_d1", "degree_d2", "sle_weaving", "sie_weaving"):
        assert np.array_equal(head[col].to_numpy(), cut[col].to_numpy()), col
    centred = run_engine(tracks, EngineParams()).polynomials.sort("agent_id", "frame")
    assert not np.allclose(centred["closeness_d1"].to_numpy(), full["closeness_d1"].to_numpy())
