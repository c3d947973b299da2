"""Learning really happens: a quick-preset DQN beats the random policy on return (slow).

Run: ``.venv/bin/pytest -m slow tests/nav/test_learning.py -s``. Both policies meet the same 20
seeded scenes (paired comparison); the margin is on the mean episode return.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from stylepredict.nav.evaluate import evaluate_policy
from stylepredict.nav.train import train_policy

MARGIN = 1.2  # trained mean return must exceed the random policy's by 20 %
EPISODES = 20


@pytest.mark.slow
@pytest.mark.timeout(3600)  # two 8000-step trainings; ~12 min each on a loaded 2-core machine
@pytest.mark.parametrize("policy", ["mlp", "gcn"])
def test_quick_preset_beats_random(policy: str, tmp_path: Path) -> None:
    result = train_policy(
        policy, "default", 10, "quick", seed=0, track=False, torch_threads=1, out_dir=tmp_path
    )
    trained = evaluate_policy(result.policy, episodes=EPISODES, track=False).summary()
    random = evaluate_policy(
        "random", "default", 10, episodes=EPISODES, preset="quick", track=False
    ).summary()
    print(f"\n{policy}: trained {trained}\nrandom {random}")
    assert trained["mean_return"] > MARGIN * random["mean_return"]
    assert trained["collision_rate"] < random["collision_rate"]
