"""The hybrid's control (experiments/projection.py): the judge agrees with the jitted greedy
evaluation, and the projection acts without the previous action."""

import numpy as np

from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS
from delay_rl_ros.experiments.delays import constant_delay
from delay_rl_ros.experiments.projection import (
    _augmented,
    _memoryless,
    _projected,
    greedy_returns,
)
from delay_rl_ros.experiments.train import TrainSpec, evaluate, train_run

NEAR_GOAL = np.array([[0.05, -0.05, 0.0, 0.0], [0.1, 0.05, 0.1, -0.1], [-0.1, 0.1, 0.0, 0.0],
                      [0.3, -0.2, 0.0, 0.0]])
"""Starts in or near the goal region: the returns of even a weak policy differ from −60."""


def _trained(method):
    spec = TrainSpec(dict(LEARNER_DEFAULTS) | {"algorithm": method, "table_size": 2**16},
                     constant_delay(0.037), episodes=300, seed=3)
    return train_run(spec)[1]


def test_the_judge_equals_the_jitted_greedy_evaluation_for_both_learners():
    for method, choose in (("dSARSA(0.92)", _memoryless), ("SARSA(0.92)+aug", _augmented)):
        learner = _trained(method)
        judged, counts = greedy_returns(learner.agent.q, choose, NEAR_GOAL, "hold", seed=0)
        jitted = evaluate(learner, constant_delay(0.037), NEAR_GOAL)
        assert np.array_equal(judged, jitted), (method, judged, jitted)
        assert counts.sum() == 60 * len(NEAR_GOAL) and judged.max() > -60


def test_the_projection_ignores_the_previous_action_and_weights_it():
    q = _trained("SARSA(0.92)+aug").agent.q
    x = NEAR_GOAL[1]
    uniform = _projected(np.full(25, 1 / 25))
    assert uniform(q, x, q.action_grid[0]) == uniform(q, x, q.action_grid[24])
    values = np.array([q.grid_values(np.r_[x, b]) for b in q.action_grid])
    for b in (0, 12, 24):  # all weight on one previous action: the augmented choice after it
        one = np.zeros(25)
        one[b] = 1.0
        assert _projected(one)(q, x, None) == int(np.argmax(values[b])) == \
            _augmented(q, x, q.action_grid[b])
