"""``delay-rl bench arms`` (issue 28, item 6): its n-link chains load as MuJoCo writes them
(n motors, gravity, the goal upright) and its two measurements run on them."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")

from delay_rl_ros.bench.speed import arms  # noqa: E402
from delay_rl_ros.core.arm.arm_description import ArmDescription  # noqa: E402
from delay_rl_ros.core.plants import make_engine  # noqa: E402


@pytest.mark.parametrize("n", [2, 4])
def test_the_chains_have_n_motored_joints_and_the_bench_measures_them(tmp_path, n):
    path = tmp_path / "chain.xml"
    path.write_text(arms.chain_mjcf(n))
    engine = make_engine("mujoco", str(path))
    desc = ArmDescription.from_engine(engine)
    assert desc.n_joints == n and desc.torque_grid().shape == (5**n, n)
    assert desc.torque_limits[:2] == (4.0, 3.0)
    assert arms._train_rate(engine, desc, episodes=2, seed=0) > 0
    assert 0 < arms._observation_cost(desc, observations=30) < 1.0
