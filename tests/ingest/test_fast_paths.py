"""The fast paths of ingest against independent references.

* ``tracks.resample`` (one numpy pass over all agents) against the per-agent loop it replaced,
  kept here verbatim as the reference, on random asynchronous tracks (hypothesis).
* The numba batch ``TrackedAgentArray`` decoder against mcap_ros2's own decoder, and its
  errors against the per-message reference decoder.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from polars.testing import assert_frame_equal

from stylepredict.ingest.cdr import (
    BatchDecodeError,
    FastTrackedAgentArray,
    _decode_batch_reference,
    decode_tracked_agent_batch,
)
from stylepredict.ingest.observations import Observations
from stylepredict.tracks import DropReport, conform_tracks, resample, validate_raw

# -- resample: the per-agent loop of the first version, as the reference ------------------------


def reference_resample(
    raw: pl.DataFrame,
    rate: float,
    max_gap: float,
    t0: dict[str, float] | None = None,
) -> tuple[pl.DataFrame | None, DropReport]:
    df, report = validate_raw(raw, on_invalid="drop")
    eps = 1e-6
    pieces: list[pl.DataFrame] = []
    origins = (
        dict(t0)
        if t0 is not None
        else dict(df.group_by("episode_id").agg(pl.col("t").min()).iter_rows())
    )
    n_outside_grid = 0
    for (episode_id, agent_id), g in df.group_by(["episode_id", "agent_id"], maintain_order=True):
        ts = g["t"].to_numpy()
        origin = origins[episode_id]
        pos = (ts - origin) * rate
        k_lo = math.ceil(pos[0] - eps)
        k_hi = math.floor(pos[-1] + eps)
        if k_hi < k_lo:
            n_outside_grid += g.height
            continue
        ks = np.arange(k_lo, k_hi + 1)
        idx = np.searchsorted(pos, ks - eps, side="left")
        idx = np.clip(idx, 0, len(pos) - 1)
        on_stamp = np.abs(pos[idx] - ks) <= eps
        right = idx
        left = np.maximum(idx - 1, 0)
        gap = ts[right] - ts[left]
        keep = on_stamp | (gap <= max_gap + 1e-9)
        ks, left, right, on_stamp = ks[keep], left[keep], right[keep], on_stamp[keep]
        if len(ks) == 0:
            continue
        span = pos[right] - pos[left]
        w = np.where(on_stamp | (span <= 0), 1.0, (ks - pos[left]) / np.where(span > 0, span, 1.0))
        left = np.where(on_stamp, right, left)
        cols: dict[str, Any] = {
            "episode_id": [episode_id] * len(ks),
            "frame": ks.astype(np.int32),
            "t": ks / rate,
            "agent_id": [agent_id] * len(ks),
        }
        for c in ("x", "y", "vx", "vy"):
            v = g[c].to_numpy(allow_copy=True).astype(float)
            cols[c] = (1 - w) * v[left] + w * v[right]
        nearer = np.where(w <= 0.5, left, right)
        cols["agent_type"] = g["agent_type"].gather(nearer).to_list()
        cols["lane"] = g["lane"].gather(nearer).to_list()
        pieces.append(pl.DataFrame(cols))
    report.add("observations between grid points with no grid point in reach", n_outside_grid)
    if not pieces:
        return None, report
    out = pl.concat(pieces, how="vertical_relaxed")
    out = out.with_columns(pl.col("vx").fill_nan(None), pl.col("vy").fill_nan(None))
    return conform_tracks(out).sort("episode_id", "frame", "agent_id"), report


@st.composite
def raw_tables(draw: st.DrawFn) -> pl.DataFrame:
    """Random asynchronous tracks: several episodes and agents, jittered stamps, gaps, stamps
    exactly on the grid, single-stamp tracks, null velocities and lanes."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    rows: list[dict[str, Any]] = []
    for e in range(draw(st.integers(1, 3))):
        ep_start = float(rng.uniform(0, 5))
        for a in range(draw(st.integers(1, 6))):
            n = int(rng.integers(1, 40))
            mode = rng.integers(0, 3)
            if mode == 0:  # on the grid
                t = ep_start + rng.integers(0, 5) / 10 + np.arange(n) / 10
            elif mode == 1:  # jittered, sometimes long gaps
                dt = rng.choice([0.03, 0.07, 0.1, 0.13, 0.6], size=n)
                t = ep_start + rng.uniform(0, 1) + np.cumsum(dt)
            else:  # dense, asynchronous
                t = ep_start + np.sort(rng.uniform(0, 3, n))
            t = np.unique(np.round(t, 9))
            for k, tk in enumerate(t):
                rows.append(
                    {
                        "episode_id": f"ep{e}",
                        "agent_id": f"a{a:02d}",
                        "t": float(tk),
                        "x": float(rng.normal(0, 50)),
                        "y": float(rng.normal(0, 5)),
                        "vx": None if rng.random() < 0.2 else float(rng.normal(20, 5)),
                        "vy": float(rng.normal(0, 1)),
                        "agent_type": ["car", "truck", None][k % 3],
                        "lane": None if rng.random() < 0.3 else int(rng.integers(0, 4)),
                    }
                )
    order = rng.permutation(len(rows))  # resample must not depend on the row order
    return pl.DataFrame([rows[i] for i in order], schema_overrides={"lane": pl.Int16})


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw=raw_tables(), rate=st.sampled_from([10.0, 25.0, 7.5]), gap=st.sampled_from([0.5, 0.2]))
def test_vectorised_resample_equals_the_per_agent_loop(
    raw: pl.DataFrame, rate: float, gap: float
) -> None:
    expect, expect_report = reference_resample(raw, rate, gap)
    if expect is None:
        with pytest.raises(Exception, match="no observation falls on the grid"):
            resample(raw, rate=rate, max_gap=gap, on_invalid="drop")
        return
    got, report = resample(raw, rate=rate, max_gap=gap, on_invalid="drop")
    assert_frame_equal(got, expect, check_exact=True)
    assert report.counts == expect_report.counts


def test_vectorised_resample_with_origins() -> None:
    """A given t0 per episode (what ingest passes) gives the same grid as the loop."""
    rng = np.random.default_rng(5)
    raw = pl.DataFrame(
        {
            "episode_id": ["e"] * 60,
            "agent_id": [f"{k % 3}" for k in range(60)],
            "t": np.repeat(np.arange(20) * 0.1 + 0.013, 3) + 1.0,
            "x": rng.normal(size=60),
            "y": rng.normal(size=60),
        }
    )
    expect, _ = reference_resample(raw, 10.0, 0.5, t0={"e": 0.5})
    got, _ = resample(raw, t0={"e": 0.5})
    assert expect is not None
    assert_frame_equal(got, expect, check_exact=True)


def test_resample_names_an_episode_without_origin() -> None:
    from stylepredict.errors import TracksError

    raw = pl.DataFrame({"episode_id": ["a", "b"], "agent_id": ["1", "1"], "t": [0.0, 0.0]})
    raw = raw.with_columns(x=pl.lit(0.0), y=pl.lit(0.0))
    with pytest.raises(TracksError, match="no origin t0 given for episode 'b'"):
        resample(raw, t0={"a": 0.0})


# -- the batch CDR decoder ----------------------------------------------------------------------

TYPE = "stylepredict_msgs/msg/TrackedAgentArray"


def _write_log(path: Path, n_msgs: int, seed: int) -> Path:
    from mcap_ros2.writer import Writer

    from stylepredict.ingest.writer import tracked_agent_array_schema

    rng = np.random.default_rng(seed)
    with open(path, "wb") as fh:
        w = Writer(fh)
        s = w.register_msgdef(TYPE, tracked_agent_array_schema())
        for f in range(n_msgs):
            t = 10**18 + f * 10**8
            agents = [
                {
                    "id": "v" * int(rng.integers(0, 9)) + f"{k}é",  # odd lengths, non-ASCII
                    "x": float(rng.normal(0, 100)),
                    "y": float(rng.normal(0, 10)),
                    "vx": math.nan if k % 4 == 1 else float(rng.normal()),
                    "vy": float(rng.normal()),
                    "heading": float(rng.normal()),
                    "lane": -30000 if k == 7 else int(rng.integers(-1, 5)),
                    "agent_type": ["car", "", "pedestrian", "truck"][k % 4],
                    "label": "x" * int(rng.integers(0, 5)),
                }
                for k in range(int(rng.integers(0, 12)))
            ]
            msg = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "map"},
                "episode_id": f"ep{f % 2}",
                "agents": agents,
            }
            w.write_message("/objects", s, msg, log_time=t, publish_time=t)
        w.finish()
    return path


def test_batch_decoder_agrees_with_mcap_ros2(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = _write_log(tmp_path / "o.mcap", 200, seed=1)
    payloads, decoded = [], []
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _s, _c, m, dec in reader.iter_decoded_messages(log_time_order=False):
            payloads.append(m.data)
            decoded.append(dec)
    cols = decode_tracked_agent_batch(payloads)
    agents = [a for d in decoded for a in d.agents]
    assert cols.n_agents.tolist() == [len(d.agents) for d in decoded]
    assert cols.stamp_ns.tolist() == [
        d.header.stamp.sec * 10**9 + d.header.stamp.nanosec for d in decoded
    ]
    assert cols.frame_id == [d.header.frame_id for d in decoded]
    assert cols.episode_id == [d.episode_id for d in decoded]
    assert cols.agent_id.to_pylist() == [a.id for a in agents]
    assert cols.agent_type.to_pylist() == [a.agent_type for a in agents]
    for name in ("x", "y", "vx", "vy", "lane"):
        np.testing.assert_array_equal(getattr(cols, name), [getattr(a, name) for a in agents])
    # an empty type becomes the stand-in; the other strings are untouched
    cols = decode_tracked_agent_batch(payloads, empty_type="unknown")
    assert cols.agent_type.to_pylist() == [a.agent_type or "unknown" for a in agents]
    assert cols.agent_id.to_pylist() == [a.id for a in agents]
    # the per-message reference path makes the same substitution
    ref = _decode_batch_reference(payloads, empty_type="unknown")
    assert ref.agent_type.to_pylist() == cols.agent_type.to_pylist()


def _payloads(tmp_path: Path) -> list[bytes]:
    from stylepredict.ingest.mcap_container import McapFile

    path = _write_log(tmp_path / "o.mcap", 30, seed=2)
    with McapFile(path) as f:
        return [bytes(d) for _c, _t, d in f.iter_messages({"/objects"})]


@pytest.mark.parametrize("cut", [3, 11, 17, 30, 64, 101, -1])
def test_batch_decoder_errors_match_the_reference(tmp_path: Path, cut: int) -> None:
    """A truncated payload in the middle of a batch: same message and text as the reference."""
    payloads = _payloads(tmp_path)
    m = next(i for i, p in enumerate(payloads) if len(p) > 150)
    payloads[m] = payloads[m][:cut]
    with pytest.raises(ValueError) as ref:
        FastTrackedAgentArray.decode_into(payloads[m], Observations(), m)
    with pytest.raises(BatchDecodeError) as got:
        decode_tracked_agent_batch(payloads)
    assert got.value.position == m
    assert str(got.value) == str(ref.value)


def test_batch_decoder_rejects_bad_utf8(tmp_path: Path) -> None:
    payloads = _payloads(tmp_path)
    m = next(i for i, p in enumerate(payloads) if b"v0" in p or b"0\xc3\xa9" in p)
    k = payloads[m].index("é".encode())
    payloads[m] = payloads[m][:k] + b"\xff\xfe" + payloads[m][k + 2 :]
    with pytest.raises(BatchDecodeError, match="UnicodeDecodeError") as got:
        decode_tracked_agent_batch(payloads)
    assert got.value.position == m


def _big_endian_array(
    sec: int, nsec: int, agents: list[tuple[str, float, float, float, float, int, str]]
) -> bytes:
    """A big-endian CDR ``TrackedAgentArray`` (frame "map", episode "be") of agents
    (id, x, y, vx, vy, lane, agent_type), built by hand; heading 0, label empty."""

    def s(text: str, pos: int) -> tuple[bytes, int]:
        raw = text.encode() + b"\x00"
        out = struct.pack(">I", len(raw)) + raw
        pos += len(out)
        pad = -(pos - 4) % 4
        return out + b"\x00" * pad, pos + pad

    body = b"\x00\x00\x00\x00" + struct.pack(">iI", sec, nsec)
    pos = len(body)
    for text in ("map", "be"):
        b, pos = s(text, pos)
        body += b
    body += struct.pack(">I", len(agents))
    pos += 4
    for name, x, y, vx, vy, lane, kind in agents:
        b, pos = s(name, pos)
        body += b
        pad = -(pos - 4) % 8
        body += b"\x00" * pad + struct.pack(">5d", x, y, vx, vy, 0.0) + struct.pack(">h", lane)
        pos += pad + 42
        pad = -(pos - 4) % 4
        body += b"\x00" * pad
        pos += pad
        for text in (kind, ""):
            b, pos = s(text, pos)
            body += b
    return body


def test_batch_decoder_big_endian_payload() -> None:
    """Big-endian CDR (the reference path) gives the same columns as the hand-built values."""
    body = _big_endian_array(7, 5, [("a1", 1.5, -2.0, 3.0, 0.25, 2, "bus")])
    cols = decode_tracked_agent_batch([body])
    assert cols.stamp_ns.tolist() == [7_000_000_005]
    assert cols.agent_id.to_pylist() == ["a1"] and cols.agent_type.to_pylist() == ["bus"]
    assert (cols.x[0], cols.y[0], cols.vx[0], cols.vy[0], cols.lane[0]) == (1.5, -2.0, 3.0, 0.25, 2)


# -- the numpy checks inside validate_raw / validate_tracks ---------------------------------------


@settings(max_examples=80, deadline=None)
@given(
    rows=st.lists(
        st.tuples(
            st.sampled_from(["e1", "e2"]),
            st.one_of(st.none(), st.sampled_from(["a", "b", "B", "aa", "é"])),
            st.integers(0, 6),
            st.floats(0, 1, allow_nan=False),
        ),
        min_size=0,
        max_size=30,
        unique_by=lambda r: (r[0], r[1], r[2]),
    )
)
def test_any_backwards_matches_the_polars_predicate(rows: list[tuple]) -> None:
    from stylepredict.tracks.validate import _any_backwards

    df = pl.DataFrame(
        rows,
        schema={"episode_id": pl.String, "agent_id": pl.String, "frame": pl.Int32, "t": pl.Float64},
        orient="row",
    )
    expect = (
        df.sort("episode_id", "agent_id", "frame")
        .with_columns(
            _dt=pl.col("t").diff().over("episode_id", "agent_id"),
            _df=pl.col("frame").diff().over("episode_id", "agent_id"),
        )
        .filter((pl.col("_dt") <= 0) & (pl.col("_df") > 0))
        .height
        > 0
    )
    assert _any_backwards(df) == expect


@given(st.lists(st.one_of(st.none(), st.text(max_size=3)), max_size=20))
def test_lex_codes_sort_like_polars(values: list[str | None]) -> None:
    from stylepredict.tracks.validate import _lex_codes

    s = pl.Series(values, dtype=pl.String)
    codes = _lex_codes(s)
    by_codes = [values[i] for i in np.argsort(codes, kind="stable")]
    assert by_codes == s.sort().to_list()


def test_validate_tracks_still_names_time_going_backwards() -> None:
    from stylepredict.errors import TracksError
    from stylepredict.tracks import validate_tracks

    df = pl.DataFrame(
        {
            "episode_id": ["e"] * 6,
            "frame": [0, 1, 2, 0, 1, 2],
            "t": [0.0, 0.1, 0.2, 0.0, 0.1, 0.05],
            "agent_id": ["a", "a", "a", "b", "b", "b"],
            "x": [0.0] * 6,
            "y": [0.0] * 6,
        }
    )
    with pytest.raises(TracksError, match=r"time goes backwards.*frame 2, t=0.05"):
        validate_tracks(df)
    ok = df.with_columns(pl.col("frame").cast(pl.Float64).truediv(10).alias("t"))
    assert validate_tracks(ok)[0].height == 6


# -- validate_tracks: the in-order shortcut against the full checks -----------------------------


@st.composite
def grid_tables(draw: st.DrawFn) -> pl.DataFrame:
    """Tracks tables, mostly valid and in order, sometimes not: shuffled rows, a duplicate,
    a stamp going back, an episode with one agent, t not frame / rate, null ids."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    rows: list[dict[str, Any]] = []
    for e in range(draw(st.integers(1, 3))):
        n_agents = draw(st.integers(1, 4))
        for f in range(int(rng.integers(1, 6))):
            for a in range(n_agents):
                if rng.random() < 0.2:
                    continue
                rows.append(
                    {
                        "episode_id": f"ep{e}",
                        "frame": f,
                        "t": f / 10 + (float(rng.normal(0, 0.03)) if rng.random() < 0.1 else 0),
                        "agent_id": f"a{a}" if rng.random() > 0.02 else None,
                        "x": float(rng.normal()),
                        "y": float(rng.normal()),
                    }
                )
    if rows and draw(st.booleans()):
        rows.append(dict(rows[int(rng.integers(0, len(rows)))]))  # a duplicate
    if draw(st.booleans()):
        rows = [rows[i] for i in rng.permutation(len(rows))]
    return pl.DataFrame(
        rows,
        schema={
            "episode_id": pl.String,
            "frame": pl.Int32,
            "t": pl.Float64,
            "agent_id": pl.String,
            "x": pl.Float64,
            "y": pl.Float64,
        },
    )


def _outcome(fn: Any, df: pl.DataFrame, **kw: Any) -> tuple[str, Any]:
    from stylepredict.errors import TracksError

    try:
        out, report = fn(df, **kw)
    except TracksError as exc:
        return "error", str(exc)
    return "ok", (out, report.counts)


@settings(max_examples=150, deadline=None)
@given(
    df=grid_tables(),
    on_invalid=st.sampled_from(["raise", "drop"]),
    min_agents=st.sampled_from([1, 2, 3]),
)
def test_validate_tracks_shortcut_equals_the_full_checks(
    df: pl.DataFrame, on_invalid: str, min_agents: int
) -> None:
    from stylepredict.tracks import validate as tracks

    got = _outcome(tracks.validate_tracks, df, on_invalid=on_invalid, min_agents=min_agents)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(tracks, "_valid_in_order", lambda _df, _n: False)
        expect = _outcome(tracks.validate_tracks, df, on_invalid=on_invalid, min_agents=min_agents)
    assert got[0] == expect[0]
    if got[0] == "error":
        assert got[1] == expect[1]
    else:
        assert_frame_equal(got[1][0], expect[1][0], check_exact=True)
        assert got[1][1] == expect[1][1]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw=raw_tables(), rate=st.sampled_from([10.0, 7.5]))
def test_resample_output_is_valid_as_it_stands(raw: pl.DataFrame, rate: float) -> None:
    """What resample returns passes validate_tracks unchanged (with min_agents=1): it is on its
    grid, sorted, without duplicates, and the shortcut of validate_tracks recognises it."""
    from stylepredict.tracks import validate as tracks

    try:
        out, _ = resample(raw, rate=rate, on_invalid="drop")
    except Exception as exc:
        assert "no observation falls on the grid" in str(exc)
        return
    assert tracks._valid_in_order(out, 1)
    again, report = tracks.validate_tracks(out, min_agents=1)
    assert_frame_equal(again, out, check_exact=True)
    assert not report.counts


def test_resample_far_apart_stamps_take_the_sorting_path() -> None:
    """Two tracks of one episode a day apart: too many (episode, frame) buckets for the
    counting sort, so the grid points are sorted instead; same result as the reference."""
    rng = np.random.default_rng(3)
    t = np.r_[np.arange(30) * 0.1 + 0.02, 86_400 + np.arange(30) * 0.1 + 0.05]
    raw = pl.DataFrame(
        {
            "episode_id": ["f"] * 60 + ["e"] * 60,
            "agent_id": (["a"] * 30 + ["b"] * 30) * 2,
            "t": np.r_[t, t + 0.01],
            "x": rng.normal(size=120),
            "y": rng.normal(size=120),
        }
    )
    expect, _ = reference_resample(raw, 10.0, 0.5)
    got, _ = resample(raw)
    assert expect is not None
    assert_frame_equal(got, expect, check_exact=True)


def test_ingest_of_big_endian_messages(tmp_path: Path) -> None:
    """An MCAP of big-endian CDR arrays goes through the reference decoder inside the fast
    path: the tracks hold the hand-built values (an empty type becomes "unknown")."""
    from mcap.writer import Writer

    from stylepredict.ingest import ingest_file
    from stylepredict.ingest.writer import tracked_agent_array_schema

    path = tmp_path / "be.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema(TYPE, "ros2msg", tracked_agent_array_schema().encode())
        cid = w.register_channel("/objects", "cdr", sid)
        for f in range(3):
            body = _big_endian_array(
                5,
                f * 100_000_000,
                [("a1", 1.0 + f, -1.0 - f, 1.0, 0.0, 0, "bus"), ("b2", 9.0, -9.0, 1.0, 0.0, 1, "")],
            )
            t = 5 * 10**9 + f * 10**8
            w.add_message(cid, log_time=t, data=body, publish_time=t)
        w.finish()
    tracks = ingest_file(path).tracks
    assert tracks["frame"].to_list() == [0, 0, 1, 1, 2, 2]
    assert tracks["agent_id"].to_list() == ["a1", "b2"] * 3
    assert tracks["x"].to_list() == [1.0, 9.0, 2.0, 9.0, 3.0, 9.0]
    assert tracks["y"].to_list() == [-1.0, -9.0, -2.0, -9.0, -3.0, -9.0]
    assert tracks["agent_type"].to_list() == ["bus", "unknown"] * 3
    assert tracks["lane"].to_list() == [0, 1] * 3
