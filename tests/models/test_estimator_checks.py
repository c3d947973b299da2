"""scikit-learn's estimator checks (``parametrize_with_checks``) on every classifier the project
builds, so that ``clone``, ``GridSearchCV``, ``cross_val_score`` and scikit-learn's conventions
(errors, fitted checks, ``n_features_in_``, class weights) hold for ours as for its own.

The checks that do not apply are listed with the reason, per estimator (reported as xfail).
"""

from __future__ import annotations

from typing import Any

from sklearn.base import BaseEstimator
from sklearn.pipeline import Pipeline
from sklearn.utils.estimator_checks import (
    check_get_params_invariance,
    check_no_attributes_set_in_init,
    check_parameters_default_constructible,
    check_set_params,
    parametrize_with_checks,
)

from stylepredict.models import make_model
from stylepredict.models.rnn import SequenceRNNClassifier

# The MLP's checks fit dozens of times: a small network with few updates keeps them fast and
# still learns scikit-learn's toy problems (check_classifiers_train asks for > 83 % accuracy).
FAST_MLP = {"hidden_sizes": (16,), "min_updates": 60, "epochs": 5}

PIPELINE_MUTATES_STEPS = (
    "scikit-learn's Pipeline fits its steps in place (sklearn does not run check_estimator on "
    "meta-estimators either)"
)


def _estimators() -> list[BaseEstimator]:
    out = [make_model(name) for name in ("lr", "svm", "dane", "cheung", "majority")]
    out.append(make_model("mlp").set_params(**FAST_MLP))
    return out


def _expected_failures(estimator: BaseEstimator) -> dict[str, str]:
    if not isinstance(estimator, Pipeline):
        return {}
    expected = {
        "check_estimators_overwrite_params": PIPELINE_MUTATES_STEPS,
        "check_dont_overwrite_parameters": PIPELINE_MUTATES_STEPS,
    }
    last = estimator.steps[-1][1]
    if getattr(last, "solver", None) == "liblinear":  # the Cheung et al. lasso
        expected["check_classifier_not_supporting_multiclass"] = (
            "liblinear's lasso is one-vs-rest for several classes while the Pipeline's tags "
            "say binary; the project trains it on two classes only"
        )
        expected["check_fit2d_1sample"] = (
            "liblinear's own message for one sample ('needs samples of at least 2 classes')"
        )
    return expected


@parametrize_with_checks(_estimators(), expected_failed_checks=_expected_failures)
def test_sklearn_estimator_checks(estimator: Any, check: Any) -> None:
    check(estimator)


def test_rnn_follows_the_estimator_api() -> None:
    """The RNN reads variable-length sequences, not feature matrices, so the data checks do
    not apply; the API checks (parameters, cloning, set/get_params) do."""
    name = "SequenceRNNClassifier"
    check_parameters_default_constructible(name, SequenceRNNClassifier())
    check_no_attributes_set_in_init(name, SequenceRNNClassifier())
    check_get_params_invariance(name, SequenceRNNClassifier())
    check_set_params(name, SequenceRNNClassifier())
