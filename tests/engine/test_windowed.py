"""The engine over blocks of frames gives ``run_engine``'s values on the whole table."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from stylepredict.engine.features import EngineParams, run_engine
from stylepredict.engine.windowed import FRAME_COLUMNS, WindowedEngine, margin_frames
from stylepredict.tracks import conform_tracks

RATE = 10.0  # [Hz]
KEYS = ["episode_id", "agent_id", "frame"]


def _traffic(frames: int, agents: int, seed: int, episode: str = "ep") -> pl.DataFrame:
    """Agents entering and leaving a 3-lane road at their own times, weaving, one with a gap
    and some with missing velocities (derived from positions by the engine)."""
    rng = np.random.default_rng(seed)
    parts = []
    for a in range(agents):
        first = int(rng.integers(0, frames // 2))
        last = int(rng.integers(first + 30, frames + 1))
        f = np.arange(first, min(last, frames))
        if a == 1:  # a gap of 25 frames: two runs of one agent
            f = f[(f < first + 40) | (f > first + 64)]
        t = f / RATE
        v = rng.uniform(12, 30)
        amp = rng.uniform(0, 1.8)
        x = 8.0 * a + v * t
        y = 3.5 * (a % 3) + amp * np.sin(t * rng.uniform(0.3, 1.5))
        vx = np.full(len(f), v)
        vy = amp * np.cos(t)
        vx_col = pl.Series(vx) if a % 4 else pl.Series([None] * len(f), dtype=pl.Float64)
        parts.append(
            pl.DataFrame(
                {
                    "episode_id": episode,
                    "frame": f,
                    "t": t,
                    "agent_id": f"car{a}",
                    "x": x,
                    "y": y,
                    "vx": vx_col,
                    "vy": vy,
                }
            )
        )
    return conform_tracks(pl.concat(parts, how="vertical_relaxed"))


def _per_frame(result_poly: pl.DataFrame, result_styles: pl.DataFrame) -> pl.DataFrame:
    cols = [c for c in FRAME_COLUMNS if c in result_poly.columns]
    return result_poly.select(*KEYS, "t", *cols).join(result_styles.drop("t"), on=KEYS).sort(KEYS)


def _assert_same(got: pl.DataFrame, ref: pl.DataFrame, exact: tuple[str, ...] = ()) -> None:
    assert got.columns == ref.columns
    assert got.height == ref.height
    for c in got.columns:
        if got[c].dtype in (pl.String, pl.Categorical) or c in exact:
            assert got[c].to_list() == ref[c].to_list(), c
        else:
            np.testing.assert_allclose(
                got[c].to_numpy().astype(float),
                ref[c].to_numpy().astype(float),
                rtol=1e-9,
                atol=1e-12,
                err_msg=c,
            )


@pytest.mark.parametrize(
    "params",
    [
        EngineParams(),
        EngineParams(causal=True),
        EngineParams(kinematic_features=True, window=21),
        EngineParams(alpha="gcv"),  # not windowable: the whole table at once
        EngineParams(position_noise=0.3, seed=4),  # not windowable either
    ],
    ids=["centred", "causal", "kinematic-T21", "gcv", "noise"],
)
def test_blocks_equal_the_whole_table(params: EngineParams) -> None:
    tracks = pl.concat([_traffic(400, 14, 1, "a"), _traffic(260, 9, 2, "b")])
    whole = run_engine(tracks, params)
    engine = WindowedEngine(tracks, params, block_frames=1)  # raised to the margin
    blocks = list(engine.blocks())
    got = pl.concat(blocks).sort(KEYS)
    _assert_same(got, _per_frame(whole.polynomials, whole.styles), exact=("frame", "degree"))
    _assert_same(engine.features(), whole.features)
    _assert_same(
        engine.summary().sort("episode_id", "agent_id", "style"),
        whole.summary.sort("episode_id", "agent_id", "style"),
        exact=("t_sle_frame", "count"),
    )
    if params.alpha_rule() == "gcv" or params.position_noise:
        assert len(blocks) == 2  # one per episode
    else:
        assert len(blocks) >= 6  # blocks of ~110 frames (the margin) over 400 + 260 frames
        assert engine.largest_block_rows < tracks.height / 2
    assert engine.result().alpha == whole.alpha


def test_rows_held_do_not_grow_with_the_log() -> None:
    params = EngineParams()
    held = []
    for frames in (600, 2400):
        engine = WindowedEngine(_constant_traffic(frames), params, block_frames=100)
        for _ in engine.blocks():
            pass
        held.append(engine.largest_block_rows)
    block = max(100, margin_frames(params, RATE))  # blocks are at least the margin long
    assert held[0] == held[1] == block * 12  # one block of frames of 12 agents


def _constant_traffic(frames: int) -> pl.DataFrame:
    f = np.arange(frames)
    return conform_tracks(
        pl.concat(
            pl.DataFrame(
                {
                    "episode_id": "c",
                    "frame": f,
                    "t": f / RATE,
                    "agent_id": f"v{a}",
                    "x": 10.0 * a + 20.0 * f / RATE,
                    "y": np.full(frames, 3.5 * (a % 3)),
                    "vx": np.full(frames, 20.0),
                    "vy": np.zeros(frames),
                }
            )
            for a in range(12)
        )
    )


def test_margin_covers_every_reach() -> None:
    params = EngineParams(window=15, sharpness_eps_s=1.0, weave_window_s=4.0)
    # causal reach: 14 (fit) + 10 (ε at 10 Hz) + 40 (marks counted over the weave window)
    # + 41 (a mark's sharpness history: ε + the weave window + 1) - 10 (ε counted twice)
    assert margin_frames(params, RATE) >= 14 + 40 + 41
