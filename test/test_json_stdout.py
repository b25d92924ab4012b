"""``--json``: stdout holds only JSON, on every command that has the flag (issue 29, item 3).

``delay-rl ... --json | jq`` must parse: the words (a summary line, warnings, where the
checkpoint went) go to stderr. Each command runs once on small inputs and its whole stdout is
parsed as strict JSON (no NaN, which ``jq`` and most parsers refuse). ``identify --json`` needs
a live arm and is parsed the same way by ``test_identify_cli.py``; the ``--json`` options of
``experiment`` name output files, not stdout.
"""

from __future__ import annotations

import json

import pytest
from cli_in_process import run_cli
from test_learn_from_bag import SAMPLE

from delay_rl_ros.core.plants import PAPER_ARM_MODEL

SMALL_TRAINING = ("--episodes", "4", "--eval-episodes", "2", "--table-size", "1024",
                  "--workers", "1", "--no-progress")

COMMANDS = {
    "analyze": lambda tmp: ("analyze", str(SAMPLE), "--out", str(tmp / "a"), "--no-figures"),
    "bag info": lambda tmp: ("bag", "info", str(SAMPLE)),
    "learn-from-bag": lambda tmp: ("learn-from-bag", str(SAMPLE), "--out", str(tmp / "l.ckpt")),
    "train arm": lambda tmp: ("train", "arm", *SMALL_TRAINING, "--out", str(tmp / "t.ckpt")),
    "train arm --plant mujoco": lambda tmp: (
        "train", "arm", "--plant", "mujoco", "--model", PAPER_ARM_MODEL, *SMALL_TRAINING,
        "--out", str(tmp / "m.ckpt")),
}


def strict_json(text: str):
    """``text`` parsed as JSON as ``jq`` reads it: NaN and Infinity are refused."""
    def refuse(name: str):
        raise ValueError(f"{name} is not JSON")
    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("name", COMMANDS)
def test_json_stdout_is_only_json(tmp_path, name):
    r = run_cli(*COMMANDS[name](tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    assert isinstance(strict_json(r.stdout), dict), r.stdout[:300]


def test_the_words_of_train_arm_json_go_to_stderr_and_its_deploy_parameters_into_the_json(
        tmp_path):
    r = run_cli(*COMMANDS["train arm --plant mujoco"](tmp_path), "--json")
    report = strict_json(r.stdout)
    assert "deploy with the learner parameters" in r.stderr
    assert "checkpoint:" in r.stderr
    assert report["deploy_learner_parameters"]["torque_limits"] == [1.5, 1.0]
