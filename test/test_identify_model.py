"""identify's model from the arm's own MuJoCo file (issue 22 §1): the identification's mass
matrix and damping read off MJCF/URDF, for learner_node (identify_model) and delay-rl identify."""

import subprocess
import sys

import numpy as np
import pytest

from delay_rl_ros.core.envs.two_link_arm import ArmParameters
from delay_rl_ros.core.identification.delay_identification import ModelParameters
from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS, identifier_config
from delay_rl_ros.core.plants import REAL_ARM, make_engine


def test_the_paper_arm_s_mjcf_gives_eq_13_s_parameters_and_the_knobs_scale_them():
    nominal = make_engine("mujoco", "two_link_arm.xml").identification_parameters()
    assert np.allclose(nominal, ArmParameters().as_array(), rtol=1e-12, atol=1e-12)
    heavy = make_engine("mujoco", "two_link_arm.xml", knobs=REAL_ARM).identification_parameters()
    assert np.allclose(heavy[:3], REAL_ARM.mass_scale * nominal[:3])
    assert np.allclose(heavy[3:], REAL_ARM.damping_scale * nominal[3:])


def test_the_learner_s_identify_model_replaces_identify_arm():
    params = dict(LEARNER_DEFAULTS) | {"identify_arm": [0.5, 2.0, 1.0, 0.1, 0.1, 0.25, 0.25,
                                                         0.0, 0.0]}
    from_arm = identifier_config(params).arm.as_array()
    from_model = identifier_config(params | {"identify_model": "two_link_arm.xml"}).arm
    assert isinstance(from_model, ModelParameters)
    assert not np.allclose(from_arm, from_model.as_array())
    assert np.allclose(from_model.as_array(), ArmParameters().as_array())
    with pytest.raises(ValueError, match="^identify_model: .*no file 'nope.xml'"):
        identifier_config(params | {"identify_model": "nope.xml"})
    with pytest.raises(ValueError, match="5 finite numbers"):
        ModelParameters([1.0, 2.0])


def test_identify_cli_refuses_a_bad_model_in_one_line():
    r = subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", "identify", "--model",
                        "nope.xml", "--duration", "1"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "--model" in r.stderr and "nope.xml" in r.stderr
