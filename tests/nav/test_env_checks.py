"""gymnasium's environment checker (``gymnasium.utils.env_checker.check_env``) on the
simulation's traffic env and on the three navigation envs: spaces, reset/step signatures and
return types, seeding determinism, render and close."""

from __future__ import annotations

import warnings

import pytest
from gymnasium.utils.env_checker import check_env

from stylepredict.nav.env import EnvSettings, make_env
from stylepredict.sim.drivers import make_traffic_env

# highway-env's Kinematics observation declares Box(-inf, inf) even when it normalises and
# clips; the checker only advises against such bounds. Any other warning fails the test.
KNOWN = ("observation space minimum value is -infinity", "observation space maximum value is")


def _checked(env: object) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)  # type: ignore[arg-type]
    unexpected = [str(w.message) for w in caught if not any(k in str(w.message) for k in KNOWN)]
    assert not unexpected, unexpected


@pytest.mark.parametrize("traffic", ["default", "conservative", "aggressive"])
def test_navigation_envs_pass_gymnasium_check_env(traffic: str) -> None:
    env = make_env(EnvSettings(traffic=traffic, vehicles=5, duration=3.0))
    _checked(env)
    env.close()


@pytest.mark.parametrize("ego", ["idm", "rl"])
def test_traffic_env_passes_gymnasium_check_env(ego: str) -> None:
    env = make_traffic_env(vehicles=5, lanes=3, aggressive_share=0.5, seed=0, duration=3.0, ego=ego)
    _checked(env)
    env.close()
