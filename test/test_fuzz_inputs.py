"""A short, fixed-seed run of the CLI input fuzzer (``delay_rl_ros.bench.robustness.fuzz_inputs``;
the long run is ``delay-rl bench fuzz``): damaged bags, YAML params files, checkpoints and
figure CSVs given to every command that reads them end in exit 0 or exit 2 with one line, never
a traceback, and no input file is written over."""

from __future__ import annotations

from delay_rl_ros.bench.robustness.fuzz_inputs import _mutate_bytes, fuzz


def test_damage_is_reproducible_and_varied():
    import random
    data = bytes(range(256)) * 40
    a = [_mutate_bytes(data, random.Random(5)) for _ in range(1)]
    b = [_mutate_bytes(data, random.Random(5)) for _ in range(1)]
    assert a == b
    rng = random.Random(1)
    kinds = {_mutate_bytes(data, rng)[0] for _ in range(200)}
    assert kinds == {"flip", "cut", "insert", "zero", "random", "empty", "swap", "dup"}


def test_no_command_fails_badly_on_damaged_input_files(tmp_path):
    cases = fuzz(1, seed=1, work=tmp_path, adversarial=3)
    commands = {c.command for c in cases}
    assert commands >= {"bag info", "bag info --verify", "bag repair", "analyze",
                        "learn-from-bag", "replay --dry-run", "learn-from-bag --params-file",
                        "learn-from-bag --resume", "experiment plot"}
    failed = [c for c in cases if c.problem]
    assert not failed, "\n".join(f"{c.command} [{c.damage}]: {c.problem}" for c in failed)
    assert any(c.code == 2 for c in cases)  # the damage was noticed somewhere
