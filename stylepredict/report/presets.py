"""Presets: the sizes of one ``paper_tables`` run (episodes, folds, permutations, ...)."""

from __future__ import annotations

from dataclasses import dataclass

from stylepredict.engine.noise import PAPER_EPSILONS
from stylepredict.errors import ConfigError


@dataclass(frozen=True)
class Preset:
    """Sizes of one ``paper_tables`` run.

    Attributes:
        name: preset name.
        episodes: simulated episodes per Table II setting (the paper: 100).
        duration: episode length [s].
        densities: N values of Table II (at ``default_lanes``).
        lanes: L values of Table II (at ``default_vehicles``).
        epsilons: noise ε values of Table II (on the default setting).
        default_vehicles: N of the default setting.
        default_lanes: L of the default setting.
        aggressive_share: share of aggressive drivers.
        folds: outer cross-validation folds of Table IV.
        tune: nested hyper-parameter search in Table IV.
        permutation_rounds: label permutations per Table IV row (0: no p-values; 200 in
            ``quick``, so p resolves to 0.005; 99 in ``full``, p to 0.01).
        svm_permutation_rounds: label permutations of the RBF-SVM rows instead (None: the
            same as the others). At the paper's sizes one permutation of the SVM row costs
            ~26 CPU-s, of the other rows 0.1-1 CPU-s (docs/BENCHMARKS.md, "Full presets").
        n_bootstrap: episode-bootstrap resamples of Table IV's 95 % intervals.
        speed_matched_episodes: episodes of the default cell simulated under the
            speed-matched control (Table IV's speed-matched rows; 0: none).
        models: models of Table IV.
        nav: navigation preset to run for Table V, or None (Table V not run unless a finished
            grid folder is given).
        workers: simulation processes (1: in this process).
    """

    name: str
    episodes: int
    duration: float
    densities: tuple[int, ...] = (5, 13, 20, 25)
    lanes: tuple[int, ...] = (2, 4, 6, 8)
    epsilons: tuple[float, ...] = PAPER_EPSILONS
    default_vehicles: int = 20
    default_lanes: int = 4
    aggressive_share: float = 0.3
    folds: int = 5
    tune: bool = True
    permutation_rounds: int = 200
    svm_permutation_rounds: int | None = None
    n_bootstrap: int = 1000
    speed_matched_episodes: int = 0
    models: tuple[str, ...] = ("lr", "rnn", "svm", "mlp", "dane", "cheung", "majority")
    nav: str | None = None
    workers: int = 2

    def settings(self) -> list[tuple[int, int]]:
        """The distinct (N, L) cells to simulate, the default one first."""
        cells = [(self.default_vehicles, self.default_lanes)]
        cells += [(n, self.default_lanes) for n in self.densities]
        cells += [(self.default_vehicles, n_lanes) for n_lanes in self.lanes]
        seen: list[tuple[int, int]] = []
        for c in cells:
            if c not in seen:
                seen.append(c)
        return seen


PRESETS: dict[str, Preset] = {
    # CI-sized: every row of every table, one short episode per cell, no inner search.
    # The torch models (rnn, mlp) are left out here (Table IV's note says so): they cost most of
    # the run; the reproducibility test covers them on a smaller scene.
    "test": Preset(
        "test",
        episodes=1,
        duration=10.0,
        folds=2,
        tune=False,
        workers=1,
        models=("lr", "svm", "dane", "cheung", "majority"),
        permutation_rounds=0,
        speed_matched_episodes=2,  # grouped CV needs two episodes
    ),
    # minutes on the 2-core machine (most of it the 200 permuted refits of every Table IV row)
    "quick": Preset(
        "quick", episodes=3, duration=25.0, folds=3, tune=False, speed_matched_episodes=6
    ),
    # the paper's sizes: 100 episodes per setting, 40 s each, the full navigation grid
    "full": Preset(
        "full",
        episodes=100,
        duration=40.0,
        folds=5,
        tune=True,
        nav="full",
        speed_matched_episodes=100,
        # 13,000 agents: a permuted refit of a row's five folds costs 0.1-1 CPU-s (LR rows) and
        # ~11 CPU-s (RBF-SVM), docs/BENCHMARKS.md "Full presets". 99 permutations per row (p
        # resolves to 0.01); the SVM row 19, the fewest that can reject at 5 % (p = 1/20).
        permutation_rounds=99,
        svm_permutation_rounds=19,
    ),
}


def get_preset(name: str) -> Preset:
    """The preset called ``name``.

    Raises:
        ConfigError: no such preset.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"preset must be one of {tuple(PRESETS)}, got {name!r}") from None
