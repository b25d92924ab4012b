"""Fuzzing of every CLI command's input files (issue 9): bags, CSVs, checkpoints, YAML.

Each case takes a valid seed file (the sample bag, a fig6 CSV, a checkpoint, the learner's
params file), damages it (random or adversarial: flipped bits, cuts, inserted or zeroed
blocks, random bytes, empty, a swapped region, structured YAML/CSV/pickle nonsense) and runs
the command on it in-process through ``delay_rl_ros.cli.main.main``. A case passes when

* the command returns 0 or 2, and with 2 prints exactly one line on stderr;
* no exception escapes (that would be a traceback for the user);
* no input file is written over (every input's bytes are unchanged afterwards; ``bag repair``
  may rewrite its bag only while the original stays beside it as ``.orig``).

``delay-rl bench fuzz``: many cases per command (``--quick``: a few); the test suite runs a
short fixed-seed version. Outputs go to a scratch folder, never next to the inputs.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import pickle
import random
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]
SAMPLE_BAG = REPO / "bags" / "sample" / "run"
LEARNER_YAML = REPO / "config" / "learner_node.yaml"


# ---------------------------------------------------------------------------- damage


def _mutate_bytes(data: bytes, rng: random.Random) -> tuple[str, bytes]:
    """One random damage of ``data``: (what, damaged bytes)."""
    n = len(data)
    kind = rng.choice(["flip", "cut", "insert", "zero", "random", "empty", "swap", "dup"])
    b = bytearray(data)
    if kind == "flip" and n:
        for _ in range(rng.randint(1, 40)):
            b[rng.randrange(n)] ^= 1 << rng.randrange(8)
    elif kind == "cut" and n:
        b = b[:rng.randrange(n)]
    elif kind == "insert":
        at = rng.randrange(n + 1)
        b[at:at] = rng.randbytes(rng.randint(1, 512))
    elif kind == "zero" and n:
        at = rng.randrange(n)
        b[at:at + rng.randint(1, 4096)] = bytes(min(4096, n - at))
    elif kind == "random":
        b = bytearray(rng.randbytes(max(1, n if rng.random() < 0.5 else rng.randint(1, 256))))
    elif kind == "empty":
        b = bytearray()
    elif kind == "swap" and n > 16:
        i, j = sorted(rng.sample(range(n), 2))
        w = min(rng.randint(1, 256), j - i)
        b[i:i + w], b[j:j + w] = b[j:j + w], b[i:i + w]
    elif kind == "dup" and n:
        at = rng.randrange(n)
        b[at:at] = b[at:at + rng.randint(1, 2048)]
    return kind, bytes(b)


_YAML_NONSENSE = [
    "", "[1, 2, 3]\n", "learner_node: 5\n", "learner_node:\n  ros__parameters: [1]\n",
    "learner_node:\n  ros__parameters:\n    alpha: .nan\n",
    "learner_node:\n  ros__parameters:\n    alpha: -1\n    gamma: 7\n",
    "learner_node:\n  ros__parameters:\n    unknown_thing: 1\n",
    "learner_node:\n  ros__parameters:\n    control_period: 'abc'\n",
    "learner_node:\n  ros__parameters:\n    torque_limits: [1]\n",
    "learner_node:\n  ros__parameters:\n    algorithm: 'dSARSA(7)'\n",
    "a: &a [*a]\n", "a: !!python/object/apply:os.system ['true']\n", "\t- :\n", "{{{{",
    "learner_node:\n  ros__parameters:\n    table_size: 99999999999999999999\n",
]

_CSV_NONSENSE = [
    "", "method\n", "a,b,c\n1,2,3\n",
    "method,lambda,alpha,delay_steps,jitter,effective,run,episode,return\n"
    "dSARSA(0.9),0.9,x,0,0,none,0,0,1\n",
    "method,lambda,alpha,delay_steps,jitter,effective,run,episode,return\n"
    "nonsense,0.9,0.4,0,0,none,0,0,1\n",
    "method,lambda,alpha,delay_steps,jitter,effective,run,episode,return\n"
    "dSARSA(0.9),0.9,0.4,0,0,none,0,0,nan\n",
    "method,lambda,alpha,delay_steps,jitter,effective,run,episode,return\n"
    "dSARSA(0.9),0.9,0.4,0,0,none,-1,0,inf\n",
    "method,lambda,alpha,delay_steps,jitter,effective,run,episode,return\n" + "\x00" * 50,
]


def _checkpoint_nonsense(good: dict) -> list[bytes]:
    import numpy as np
    bad_shape = dict(good, weights=np.zeros(3))
    nan = dict(good, weights=np.full_like(good["weights"], np.nan))
    no_rng = {k: v for k, v in good.items() if k != "rng"}
    from delay_rl_ros.core.live.checkpoint import checkpoint_bytes

    # old-format pickles (refused unless trusted), then the format's own nonsense
    return [pickle.dumps(x) for x in ([1, 2], "text", None, bad_shape)] + [
        checkpoint_bytes(x) for x in ({}, bad_shape, nan, no_rng,
                                      dict(good, rng={"bit_generator": "Nope"}),
                                      dict(good, method="Q(7)"), dict(good, updates="many"),
                                      dict(good, trained_for={"h": "x"}))]


# ---------------------------------------------------------------------------- running


@dataclass
class Case:
    command: str
    damage: str
    code: int | None
    stderr_lines: int
    problem: str  # "" = passed


def _digests(paths: list[Path]) -> dict[Path, str]:
    out = {}
    for root in paths:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for f in files:
            out[f] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def run_cli(argv: list[str]) -> tuple[int | None, str, str]:
    """``delay-rl ARGV`` in this process: (exit code or None if an exception escaped, stdout,
    stderr or the exception)."""
    from delay_rl_ros.cli.main import main
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code if isinstance(exc.code, int) else 2
    except Exception as exc:  # noqa: BLE001 - what a user would see as a traceback
        return None, out.getvalue(), f"{type(exc).__name__}: {exc}"
    return code, out.getvalue(), err.getvalue()


def _judge(command: str, damage: str, argv: list[str], inputs: list[Path],
           repairs: bool = False) -> Case:
    before = _digests(inputs)
    code, _out, err = run_cli(argv)
    lines = [line for line in err.strip().splitlines() if line.strip()]
    problem = ""
    if code is None:
        problem = f"exception: {err}"
    elif code not in (0, 2):
        problem = f"exit {code}"
    elif code == 2 and len(lines) != 1:
        problem = f"exit 2 with {len(lines)} lines on stderr"
    after = _digests(inputs)
    for path, digest in before.items():
        if after.get(path) == digest:
            continue
        backup = path.with_name(path.name + ".orig")
        kept = backup.is_file() and hashlib.sha256(backup.read_bytes()).hexdigest() == digest
        if not (repairs and kept):
            problem = problem or f"input {path.name} written over"
    return Case(command, damage, code, len(lines), problem)


def _bag_commands(bag: Path, scratch: Path) -> list[tuple[str, list[str], bool]]:
    return [
        ("bag info", ["bag", "info", str(bag)], False),
        ("bag info --verify", ["bag", "info", "--verify", str(bag)], False),
        ("bag repair", ["bag", "repair", str(bag)], True),
        ("analyze", ["analyze", str(bag), "--out", str(scratch / "analysis")], False),
        ("learn-from-bag", ["learn-from-bag", str(bag), "--out", str(scratch / "ckpt.pkl")],
         False),
        ("replay --dry-run", ["replay", str(bag), "--dry-run"], False),
    ]


def _fuzz_bags(n: int, rng: random.Random, work: Path,
               record: Callable[[Case], None]) -> None:
    """``n`` damaged copies of the sample bag (its MCAP or its metadata) through every bag
    command, ``bag repair`` last as it may rewrite the bag the others read."""
    seed_mcap = (SAMPLE_BAG / "run_0.mcap").read_bytes()
    seed_meta = (SAMPLE_BAG / "metadata.yaml").read_bytes()
    for i in range(n):
        case_dir = work / f"bag{i}"
        bag = case_dir / "run"
        bag.mkdir(parents=True)
        target = rng.choice(["mcap", "mcap", "mcap", "metadata"])
        if target == "mcap":
            what, data = _mutate_bytes(seed_mcap, rng)
            (bag / "run_0.mcap").write_bytes(data)
            (bag / "metadata.yaml").write_bytes(seed_meta)
        else:
            what, data = _mutate_bytes(seed_meta, rng)
            (bag / "run_0.mcap").write_bytes(seed_mcap)
            (bag / "metadata.yaml").write_bytes(data)
        for name, argv, _repairs in _bag_commands(bag, case_dir / "out"):
            if name == "bag repair":
                continue
            record(_judge(name, f"{target}:{what}", argv, [bag]))
        name, argv, _repairs = _bag_commands(bag, case_dir / "out")[2]
        record(_judge(name, f"{target}:{what}", argv, [bag], repairs=True))


def _fuzz_params(n: int, rng: random.Random, work: Path, pick: slice,
                 record: Callable[[Case], None]) -> None:
    """The adversarial YAML files and ``n`` damaged learner params files through learn-from-bag."""
    yaml_text = LEARNER_YAML.read_text()
    yaml_cases = _YAML_NONSENSE[pick] + [
        _mutate_bytes(yaml_text.encode(), rng)[1].decode("utf-8", "replace")
        for _ in range(n)]
    for i, text in enumerate(yaml_cases):
        path = work / f"params{i}.yaml"
        path.write_text(text)
        record(_judge("learn-from-bag --params-file", f"yaml:{i}",
                      ["learn-from-bag", str(SAMPLE_BAG), "--out", str(work / f"p{i}.pkl"),
                       "--params-file", str(path)], [path, SAMPLE_BAG]))


def _fuzz_checkpoints(n: int, rng: random.Random, work: Path, pick: slice,
                      record: Callable[[Case], None]) -> None:
    """The adversarial checkpoints and ``n`` damaged good ones through learn-from-bag --resume.

    The good checkpoint is of a small-table learner (4096 weights), so each case is fast.
    """
    from delay_rl_ros.core.live.checkpoint import save_checkpoint
    from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS, build_learner

    learner = build_learner(dict(LEARNER_DEFAULTS) | {"table_size": 4096, "seed": 1})
    good_ckpt = learner.agent.state_dict() | {"episode": 3}
    save_checkpoint(work / "good.pkl", good_ckpt)
    ckpt_bytes = (work / "good.pkl").read_bytes()
    ckpts = _checkpoint_nonsense(good_ckpt)[pick] + [
        _mutate_bytes(ckpt_bytes, rng)[1] for _ in range(n)]
    for i, data in enumerate(ckpts):
        path = work / f"resume{i}.pkl"
        path.write_bytes(data)
        record(_judge("learn-from-bag --resume", f"checkpoint:{i}",
                      ["learn-from-bag", str(SAMPLE_BAG), "--out", str(work / f"r{i}.pkl"),
                       "--param", "table_size=4096", "--resume", str(path)],
                      [path, SAMPLE_BAG]))


def _fuzz_csvs(n: int, rng: random.Random, work: Path, pick: slice,
               record: Callable[[Case], None]) -> None:
    """The adversarial figure CSVs and ``n`` damaged good ones through ``experiment plot``."""
    csv_rows = ["method,lambda,alpha,delay_steps,jitter,effective,run,episode,return"]
    csv_rows += [f"dSARSA(0.92),0.92,0.4,0.74,0.0,none,{r},{e},{-100 + e + r}"
                 for r in range(2) for e in range(40)]
    csv_text = "\n".join(csv_rows) + "\n"
    csvs = _CSV_NONSENSE[pick] + [_mutate_bytes(csv_text.encode(), rng)[1].decode(
        "utf-8", "replace") for _ in range(n)]
    for i, text in enumerate(csvs):
        folder = work / f"csv{i}"
        folder.mkdir()
        path = folder / "fig6.csv"
        path.write_text(text)
        record(_judge("experiment plot", f"csv:{i}",
                      ["experiment", "plot", str(path), "--png", str(work / f"csv{i}.png")],
                      [path]))


def fuzz(cases_per_kind: int, seed: int = 0, work: Path | None = None,
         progress: Callable[[Case], None] | None = None,
         adversarial: int | None = None) -> list[Case]:
    """Run ``cases_per_kind`` randomly damaged inputs of each kind, plus the first
    ``adversarial`` (default: all) of each fixed adversarial list, through every command that
    takes that kind of file."""
    import numpy as np

    rng = random.Random(seed)
    work = Path(tempfile.mkdtemp(prefix="fuzz_")) if work is None else work
    results: list[Case] = []

    def record(case: Case) -> None:
        results.append(case)
        if progress is not None:
            progress(case)

    np.random.seed(seed)
    pick = slice(None) if adversarial is None else slice(adversarial)
    _fuzz_bags(cases_per_kind, rng, work, record)
    _fuzz_params(cases_per_kind, rng, work, pick, record)
    _fuzz_checkpoints(cases_per_kind, rng, work, pick, record)
    _fuzz_csvs(cases_per_kind, rng, work, pick, record)
    return results


def run(quick: bool = False) -> dict:
    """Entry point of ``delay-rl bench fuzz``."""
    t0 = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix="bench_fuzz_"))
    try:
        cases = fuzz(4 if quick else 60, seed=int(time.time()) % 100000, work=work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    failed = [c for c in cases if c.problem]
    by_command: dict[str, dict[str, int]] = {}
    for c in cases:
        entry = by_command.setdefault(c.command, {"cases": 0, "exit_0": 0, "exit_2": 0,
                                                  "failed": 0})
        entry["cases"] += 1
        if c.code in (0, 2):
            entry[f"exit_{c.code}"] += 1
        if c.problem:
            entry["failed"] += 1
    return {"cases": len(cases), "failed": len(failed), "by_command": by_command,
            "failures": [vars(c) for c in failed[:50]], "seconds": time.perf_counter() - t0}
