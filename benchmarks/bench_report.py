"""Annotate speed: ``stylepredict annotate`` against a plain MCAP copy of the same log.

Log: one simulated episode, N = 20 other vehicles, L = 4 lanes, 40 s at 10 Hz (401 messages of
21 agents). Measured in the same run:

- reference: read every record with ``mcap``'s reader (CRCs validated) and write it back with
  ``mcap``'s writer — the least any byte-identical copy costs;
- ours: ``annotate_log`` — the copy plus ingestion, the engine, the running-SLE rule, the
  detected events and the BehaviorArray (CDR) and SceneUpdate (protobuf) messages.

Both outputs are checked: the copied messages equal the original ones. The ratio says what the
annotation costs on top of the copy; frames/s says how far ahead of real time (10 frames/s) it
runs.

Run: ``.venv/bin/pytest -m benchmark -s -p no:cacheprovider benchmarks/bench_report.py``
or ``.venv/bin/python benchmarks/bench_report.py``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from stylepredict.report.annotate import ADDED_TOPICS, annotate_log
from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

REPEATS = 3


def plain_copy(src_path: Path, dst_path: Path) -> int:
    """Copy every schema, channel and message of an MCAP file; return the messages copied."""
    n = 0
    with open(src_path, "rb") as src, open(dst_path, "wb") as dst:
        reader = make_reader(src, validate_crcs=True)
        writer = Writer(dst)
        writer.start(profile=reader.get_header().profile, library="bench")
        summary = reader.get_summary()
        assert summary is not None
        sids = {
            k: writer.register_schema(s.name, s.encoding, s.data)
            for k, s in summary.schemas.items()
        }
        cids = {
            k: writer.register_channel(
                c.topic, c.message_encoding, sids.get(c.schema_id, 0), dict(c.metadata)
            )
            for k, c in summary.channels.items()
        }
        for _, ch, m in reader.iter_messages(log_time_order=True):
            writer.add_message(cids[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
            n += 1
        writer.finish()
    return n


def _messages(path: Path, skip: set[str]) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as fh:
        return sorted(
            (ch.topic, m.log_time, m.data)
            for _, ch, m in make_reader(fh).iter_messages()
            if ch.topic not in skip
        )


def run() -> dict[str, float]:
    """Time both variants (best of ``REPEATS``); print and return the figures."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        episode = simulate_episode(ScenarioConfig(vehicles=20, lanes=4, duration=40.0), 0)
        log = Path(episode.write(root)["mcap"])
        annotate_log(log, root / "warm.mcap")  # numba compilation out of the timing
        copy_s, ours_s = [], []
        for k in range(REPEATS):
            t = time.perf_counter()
            copied = plain_copy(log, root / f"copy{k}.mcap")
            copy_s.append(time.perf_counter() - t)
            t = time.perf_counter()
            result = annotate_log(log, root / f"ours{k}.mcap")
            ours_s.append(time.perf_counter() - t)
        original = _messages(log, set())
        assert _messages(root / "copy0.mcap", set()) == original
        # every topic annotate adds (behaviour, scene, detected events) is left out
        assert _messages(root / "ours0.mcap", set(ADDED_TOPICS)) == original
        frames = result.behavior_messages
        figures = {
            "messages": float(copied),
            "copy_s": min(copy_s),
            "annotate_s": min(ours_s),
            "ratio": min(ours_s) / min(copy_s),
            "frames_per_s": frames / min(ours_s),
        }
    print(
        f"\nannotate: {figures['messages']:.0f} messages, {result.agents} agents; plain copy "
        f"{figures['copy_s'] * 1e3:.0f} ms, annotate {figures['annotate_s'] * 1e3:.0f} ms "
        f"({figures['ratio']:.1f}x the copy), {figures['frames_per_s']:.0f} frames/s "
        f"({figures['frames_per_s'] / 10:.0f}x real time at 10 Hz)"
    )
    return figures


@pytest.mark.benchmark
def test_annotate_speed() -> None:
    figures = run()
    assert figures["frames_per_s"] > 10.0  # faster than real time, at the very least


if __name__ == "__main__":
    run()
