"""``warm_up`` loads every compiled kernel that the live route calls, before the first frame.

The test runs in a fresh interpreter (in this one, other tests have loaded the kernels already):
``warm_up`` as ``stylepredict live`` calls it, then the same session and detectors over real
frames of ring traffic; a numba dispatcher that gains a compiled signature during the real
frames is one whose loading (tenths of a second cached, seconds compiling) landed on a frame.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

PROBE = textwrap.dedent(
    """
    import json, sys
    import numba.core.registry as registry
    from stylepredict.live import LiveParams, Session
    from stylepredict.live.detectors import default_detectors
    from stylepredict.live.engine import warm_up
    from stylepredict.live.replay import tracks_frames
    from stylepredict.live.synthetic import ring_traffic

    def loaded():
        out = {}
        for name, mod in list(sys.modules.items()):
            if not name.startswith("stylepredict"):
                continue
            for attr, obj in list(vars(mod).items()):
                if isinstance(obj, registry.CPUDispatcher):
                    out[f"{obj.py_func.__module__}.{obj.py_func.__qualname__}"] = len(
                        obj.signatures
                    )
        return out

    params = LiveParams(rate=float(sys.argv[2]))
    if sys.argv[1] == "warm":
        warm_up(params)
    before = loaded()
    tracks = ring_traffic(n_agents=12, duration_s=8.0, rate=params.rate, seed=5, churn=0.3)
    s = Session(params, default_detectors())
    for frame in tracks_frames(tracks):  # the frames `stylepredict live` pushes
        s.push(frame)
    after = loaded()
    print(json.dumps({k: [before.get(k, 0), v] for k, v in after.items()}))
    """
)


def _loads(mode: str, rate: float = 10.0) -> dict[str, list[int]]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode, str(rate)], capture_output=True, text=True, check=True
    )
    result: dict[str, list[int]] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


@pytest.mark.parametrize("rate", [10.0, 50.0])  # [Hz] the warm-up runs a fixed number of frames
def test_no_kernel_is_first_loaded_on_a_real_frame_after_warm_up(rate: float) -> None:
    late = {k: v for k, v in _loads("warm", rate).items() if v[1] > v[0]}
    assert late == {}


def test_control_without_warm_up_the_kernels_load_on_the_real_frames() -> None:
    late = {k for k, v in _loads("cold").items() if v[1] > v[0]}
    # the probe sees loads: the flow frame's median kernel among them
    assert "stylepredict.detection._flow_kernels.group_medians" in late
    assert len(late) >= 2
