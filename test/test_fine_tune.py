"""Online fine-tuning from a checkpoint (issue 22 §4): learner_node's loop resumed from an
offline-trained checkpoint with train on and a small ε keeps learning from those weights on a
plant that differs from the model; with train off it only reads them."""

import numpy as np
import pytest

from delay_rl_ros.core.live.checkpoint import load_checkpoint, save_checkpoint
from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS
from delay_rl_ros.core.plants import AnalyticEngine, PlantKnobs
from delay_rl_ros.experiments.delays import constant_delay
from delay_rl_ros.experiments.fine_tune import fine_tune
from delay_rl_ros.experiments.train import TrainSpec, checkpoint_of, train_run

SMALL = {"table_size": 2**14}
REAL_ARM = PlantKnobs(mass_scale=1.2, damping_scale=1.5, coulomb_friction=0.02)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    spec = TrainSpec(dict(LEARNER_DEFAULTS) | SMALL, constant_delay(0.037), episodes=250,
                     eval_episodes=2)
    result, learner = train_run(spec)
    path = tmp_path_factory.mktemp("ft") / "offline.ckpt"
    save_checkpoint(path, checkpoint_of(learner, spec, result))
    return path


def test_fine_tuning_continues_from_the_checkpoints_weights(checkpoint):
    saved = load_checkpoint(checkpoint)
    r = fine_tune(SMALL | {"train": True, "epsilon": 0.02}, checkpoint, 12.0,
                  AnalyticEngine(None, REAL_ARM))
    assert np.array_equal(r.weights_before, saved["weights"])  # started from them
    assert r.updates_before == saved["updates"] == 250 * 60
    assert r.episode_before == 250 and r.episode_after == 250 + len(r.returns) >= 250 + 3
    assert r.updates_after - r.updates_before >= 3 * 59  # the live steps were learned
    changed = r.weights_after != r.weights_before
    assert 0 < changed.sum() < changed.size  # only the visited tiles moved


def test_deployed_greedy_the_checkpoint_is_only_read(checkpoint):
    r = fine_tune(SMALL | {"train": False}, checkpoint, 6.0, AnalyticEngine(None, REAL_ARM))
    assert len(r.returns) >= 1
    assert r.updates_after == r.updates_before
    assert np.array_equal(r.weights_after, r.weights_before)
