"""Figure presets of the paper's experiments (Sec. IV) and the jobs they expand into.

A figure (``"3"``, ``"4"`` W-maze; ``"6"``, ``"7"``, ``"jitter"``, ``"delay1.5"`` arm) has paper
defaults and a small ``quick`` preset (tests, README). :func:`build_config` merges the user's
options over the chosen preset and validates them; :func:`build_jobs` expands a config into one
:class:`Job` per run — (method, α, delay, jitter, effective-action mode, run index) — in the
order the final CSV is sorted in. Every job's seed is derived from the base seed and the job's
identity (:func:`derive_seed`), never from the order workers pick jobs up, so a result depends
only on ``--seed`` and the job, not on the worker count.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from delay_rl_ros.core.envs.two_link_arm import GOAL_PROTOCOLS
from delay_rl_ros.core.learning.agents import Method
from delay_rl_ros.core.runs.arm import STATE_WIDTHS

WMAZE_FIGURES = ("3", "4")
ARM_FIGURES = ("6", "7", "jitter", "delay1.5")

# Fig. 4's α per method (Sec. IV-A: the largest α reaching ~800 or better).
FIG4_ALPHAS = {"dQ(0)": 1.0, "dQ(0.8)": 0.2, "dSARSA(0.8)": 0.02, "Q(0.8)": 0.02,
               "SARSA(0.8)": 0.2}
# Fig. 3's α sweep: 8 values on a log scale, containing every α of Fig. 4.
FIG3_ALPHAS = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
WMAZE_METHODS = ("dQ(0)", "dQ(0.8)", "dSARSA(0.8)", "Q(0.8)", "SARSA(0.8)")

STEPS_PER_EPISODE = 60  # 3 s episodes at h = 0.05 s (core.runs.arm defaults)

# Paper defaults, then the quick preset, per figure. Keys are ExperimentConfig fields.
PRESETS: dict[str, dict[str, dict]] = {
    "3": {
        "full": {"methods": WMAZE_METHODS, "alphas": FIG3_ALPHAS, "delays": (2,), "runs": 20,
                 "steps": 1_000_000},
        "quick": {"methods": WMAZE_METHODS, "alphas": (0.02, 0.2, 1.0), "delays": (2,),
                  "runs": 3, "steps": 200_000},
    },
    "4": {
        "full": {"methods": WMAZE_METHODS, "alphas": None, "delays": (2,), "runs": 20,
                 "steps": 1_000_000},
        "quick": {"methods": WMAZE_METHODS, "alphas": None, "delays": (2,), "runs": 2,
                  "steps": 200_000},
    },
    "6": {
        "full": {"methods": ("SARSA(0.92)",), "alphas": (0.4,),
                 "delays": (0.0, 0.24, 0.5, 0.74, 1.0), "runs": 20, "episodes": 20_000},
        "quick": {"methods": ("SARSA(0.92)",), "alphas": (0.4,),
                  "delays": (0.0, 0.24, 0.5, 0.74, 1.0), "runs": 2, "episodes": 150},
    },
    "7": {
        "full": {"methods": ("dSARSA(0.92)", "SARSA(0.92)+aug"), "alphas": (0.4,),
                 "delays": (0.74,), "runs": 60, "episodes": 20_000},
        "quick": {"methods": ("dSARSA(0.92)", "SARSA(0.92)+aug"), "alphas": (0.4,),
                  "delays": (0.74,), "runs": 3, "episodes": 150},
    },
    "jitter": {
        "full": {"methods": ("dSARSA(0.92)", "SARSA(0.92)"), "alphas": (0.4,),
                 "delays": (0.74,), "jitter": 0.01, "effective": ("measured", "constant"),
                 "runs": 20, "episodes": 20_000},
        "quick": {"methods": ("dSARSA(0.92)", "SARSA(0.92)"), "alphas": (0.4,),
                  "delays": (0.74,), "jitter": 0.01, "effective": ("measured", "constant"),
                  "runs": 2, "episodes": 150},
    },
    "delay1.5": {
        "full": {"methods": ("dSARSA(0.92)", "SARSA(0.92)", "SARSA(0.92)+aug"),
                 "alphas": (0.4,), "delays": (1.5,), "runs": 20, "episodes": 20_000},
        "quick": {"methods": ("dSARSA(0.92)", "SARSA(0.92)", "SARSA(0.92)+aug"),
                  "alphas": (0.4,), "delays": (1.5,), "runs": 2, "episodes": 150},
    },
}

TITLES = {
    "3": "Large W-maze, delay {delay} steps: final performance against α ({runs} runs)",
    "4": "Large W-maze, delay {delay} steps: learning curves ({runs} runs)",
    "6": "Two-link arm, SARSA(λ) at several control delays ({runs} runs)",
    "7": "Two-link arm, τ_d = {delay}: dSARSA(λ) vs augmented-state SARSA(λ) ({runs} runs)",
    "jitter": "Two-link arm, τ_d = {delay} with ±{jitter_ms:g} ms jitter ({runs} runs)",
    "delay1.5": "Two-link arm, τ_d = {delay} ({runs} runs)",
}


class ConfigError(ValueError):
    """An invalid experiment option; the message names the option."""


@dataclass(frozen=True)
class Job:
    """One learning run: everything the worker needs, plus its place in the sort order."""

    index: int  # position in the sorted CSV
    kind: str  # "wmaze" or "arm"
    method: str  # canonical paper name, e.g. "dSARSA(0.8)"
    lam: float
    alpha: float
    delay: float  # control delay in time steps (τ_d)
    run: int
    seed: int
    steps: int = 0  # W-maze learning steps
    eval_every: int = 10_000
    episodes: int = 0  # arm episodes
    jitter: float = 0.0  # arm: half-width of the uniform delay jitter, seconds
    effective: str = "none"  # arm, delay-aware methods: "measured" or "constant"
    state_widths: tuple[float, ...] = ()
    goal: str = "hold"  # arm: goal protocol, hold | absorbing (two_link_arm.GOAL_PROTOCOLS)
    table_size: int = 2**22  # arm: weights in the tile-coding hash table
    plant: str = "analytic"  # arm: the plant engine, analytic | mujoco (core/plants)
    model: str = ""  # arm, plant mujoco: the MJCF/URDF file or a shipped model's name
    randomize: bool = False  # arm: domain randomization (the description's knob ranges)

    @property
    def agent_steps(self) -> int:
        """Learning steps the run is scheduled for (evaluations not included; an absorbing
        arm run may end episodes early, ``JobResult.agent_steps`` counts what was done)."""
        return self.steps if self.kind == "wmaze" else self.episodes * STEPS_PER_EPISODE


@dataclass
class ExperimentConfig:
    """A resolved, validated experiment: the options of ``delay-rl experiment``."""

    figure: str
    kind: str
    methods: tuple[str, ...]
    alphas: tuple[float, ...] | None  # None: Fig. 4's per-method α
    delays: tuple[float, ...]
    runs: int
    seed: int = 0
    steps: int = 0
    eval_every: int = 10_000
    episodes: int = 0
    jitter: float = 0.0
    effective: tuple[str, ...] = ("measured",)
    state_widths: str = "pi"
    goal: str = "hold"
    table_size: int = 2**22
    plant: str = "analytic"
    model: str = ""
    randomize: bool = False
    workers: int = 1
    out: Path = field(default_factory=lambda: Path("out"))
    quick: bool = False
    smooth: int = 0  # arm plots: moving-average window in episodes (0: automatic)

    def to_json(self) -> dict:
        d = asdict(self)
        d["out"] = str(self.out)
        return d

    @property
    def stem(self) -> str:
        return f"fig{self.figure}"

    @property
    def smooth_window(self) -> int:
        if self.smooth > 0:
            return self.smooth
        return max(1, min(100, self.episodes // 20))

    def title(self) -> str:
        delays = ", ".join(_fmt(d) for d in self.delays)
        title = TITLES[self.figure].format(delay=delays, runs=self.runs,
                                           jitter_ms=self.jitter * 1e3)
        if self.kind == "arm" and self.goal != "hold":
            title += f", {self.goal} goal"
        if self.kind == "arm" and self.table_size != 2**22:
            title += f", table 2^{self.table_size.bit_length() - 1}"
        if self.kind == "arm" and self.plant != "analytic":
            title += f", {self.plant} {Path(self.model or 'two_link_arm.xml').name}"
        if self.kind == "arm" and self.randomize:
            title += ", randomized"
        return title


def _fmt(x: float) -> str:
    return f"{x:g}"


def derive_seed(base_seed: int, identity: str) -> int:
    """A 31-bit seed from the base seed and a job's identity string (stable across platforms)."""
    digest = hashlib.blake2b(f"{base_seed}|{identity}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") % (2**31 - 1)


def canonical_method(name: str, kind: str) -> Method:
    """Parse a paper method name for ``kind``; errors name ``--methods``."""
    try:
        m = Method.parse(name)
    except ValueError as exc:
        raise ConfigError(f"--methods: {exc}") from None
    if kind == "wmaze" and m.augmented:
        raise ConfigError(f"--methods: {name!r}: the W-maze runner has no augmented-state "
                          "variant ('+aug' is for the arm)")
    return m


def _positive_finite(option: str, values) -> tuple[float, ...]:
    out = []
    for v in values:
        v = float(v)
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"{option} must be > 0, got {v:g}")
        out.append(v)
    return tuple(out)


def build_config(kind: str, figure: str, *, quick: bool = False, **options) -> ExperimentConfig:
    """The preset of ``figure`` (paper or quick) with every option that is not None on top."""
    figures = WMAZE_FIGURES if kind == "wmaze" else ARM_FIGURES
    if figure not in figures:
        raise ConfigError(f"--figure: unknown figure {figure!r} for {kind}; "
                          f"choose from {', '.join(figures)}")
    values = dict(PRESETS[figure]["quick" if quick else "full"])
    values.update({k: v for k, v in options.items() if v is not None})
    cfg = ExperimentConfig(figure=figure, kind=kind, quick=quick,
                           **{k: (tuple(v) if isinstance(v, list) else v)
                              for k, v in values.items()})
    validate(cfg)
    return cfg


def validate(cfg: ExperimentConfig) -> None:
    """Raise ConfigError naming the option for anything a run would fail on."""
    if not cfg.methods:
        raise ConfigError("--methods: give at least one method")
    methods = [canonical_method(m, cfg.kind).name for m in cfg.methods]
    if len(set(methods)) != len(methods):
        raise ConfigError(f"--methods: a method is given twice: {' '.join(cfg.methods)}")
    cfg.methods = tuple(methods)
    if cfg.alphas is not None:
        cfg.alphas = _positive_finite("--alphas", cfg.alphas)
        if not cfg.alphas:
            raise ConfigError("--alphas: give at least one value")
    if cfg.runs < 1:
        raise ConfigError(f"--runs must be >= 1, got {cfg.runs}")
    if cfg.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {cfg.workers}")
    if not cfg.delays:
        raise ConfigError("--delay: give at least one value")
    for d in cfg.delays:
        if not (math.isfinite(d) and d >= 0):
            raise ConfigError(f"--delay must be >= 0, got {d:g}")
    if cfg.kind == "wmaze":
        _validate_wmaze(cfg)
    else:
        _validate_arm(cfg)


def _validate_wmaze(cfg: ExperimentConfig) -> None:
    """``validate``'s W-maze options: integer delays, evaluation period, Fig. 3/4's α."""
    for d in cfg.delays:
        if float(d) != int(d):
            raise ConfigError(f"--delay must be an integer number of steps for the W-maze "
                              f"(eq. 7), got {d:g}")
    cfg.delays = tuple(int(d) for d in cfg.delays)
    if cfg.eval_every < 1:
        raise ConfigError(f"--eval-every must be >= 1, got {cfg.eval_every}")
    if cfg.steps < cfg.eval_every:
        raise ConfigError(f"--steps must be >= --eval-every ({cfg.eval_every}), "
                          f"got {cfg.steps}")
    if cfg.figure == "4" and cfg.alphas is None:
        missing = [m for m in cfg.methods if m not in FIG4_ALPHAS]
        if missing:
            raise ConfigError(f"--alphas: Fig. 4 has no paper α for {', '.join(missing)}; "
                              "give --alphas (one value, or one per method)")
    if cfg.figure == "4" and cfg.alphas is not None \
            and len(cfg.alphas) not in (1, len(cfg.methods)):
        raise ConfigError(f"--alphas: Fig. 4 takes one α or one per method "
                          f"({len(cfg.methods)}), got {len(cfg.alphas)}")
    if cfg.figure == "3" and cfg.alphas is None:
        raise ConfigError("--alphas: Fig. 3 needs an α sweep")


def _validate_arm(cfg: ExperimentConfig) -> None:
    """``validate``'s arm options: episodes, jitter, goal protocol, table, tiles, effective
    actions, α, the plant and smoothing."""
    cfg.delays = tuple(float(d) for d in cfg.delays)
    if cfg.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {cfg.episodes}")
    if not (math.isfinite(cfg.jitter) and cfg.jitter >= 0):
        raise ConfigError(f"--jitter must be >= 0 seconds, got {cfg.jitter:g}")
    if cfg.goal not in GOAL_PROTOCOLS:
        raise ConfigError(f"--goal must be one of {', '.join(GOAL_PROTOCOLS)}, "
                          f"got {cfg.goal!r}")
    if cfg.table_size < 2**10 or cfg.table_size & (cfg.table_size - 1) \
            or cfg.table_size > 2**30:
        raise ConfigError(f"--table-size must be a power of two in [2^10, 2^30], "
                          f"got {cfg.table_size}")
    if cfg.state_widths not in STATE_WIDTHS:
        raise ConfigError(f"--state-widths must be one of {', '.join(STATE_WIDTHS)}, "
                          f"got {cfg.state_widths!r}")
    bad = [e for e in cfg.effective if e not in ("measured", "constant")]
    if bad or not cfg.effective:
        raise ConfigError(f"--effective must be 'measured' or 'constant', got "
                          f"{' '.join(bad) or 'nothing'}")
    cfg.effective = tuple(dict.fromkeys(cfg.effective))
    if cfg.alphas is None:
        cfg.alphas = (0.4,)
    _validate_plant(cfg)
    if cfg.smooth < 0:
        raise ConfigError(f"--smooth must be >= 0, got {cfg.smooth}")


def _validate_plant(cfg: ExperimentConfig) -> None:
    """``--plant``/``--model``/``--randomize``: a two-joint model the plant runs can step, and
    methods they implement (``core/runs/plant_arm.py`` has no hybrid)."""
    from delay_rl_ros.core.plants import PLANTS

    if cfg.plant not in PLANTS:
        raise ConfigError(f"--plant must be one of {', '.join(PLANTS)}, got {cfg.plant!r}")
    if cfg.model and cfg.plant != "mujoco":
        raise ConfigError("--model is for --plant mujoco")
    if cfg.plant == "analytic" and not cfg.randomize:
        return
    hybrid = [m for m in cfg.methods if Method.parse(m).hybrid]
    if hybrid:
        raise ConfigError(f"--methods: {', '.join(hybrid)}: the hybrid runs on the jitted "
                          "analytic arm only (not --plant mujoco or --randomize)")
    if cfg.plant == "mujoco":
        from delay_rl_ros.core.arm.arm_description import ArmDescription
        from delay_rl_ros.core.plants import make_engine

        try:
            arm = ArmDescription.from_engine(make_engine("mujoco", cfg.model))
        except ValueError as exc:
            raise ConfigError(f"--model: {exc}") from None
        if arm.n_joints != 2:
            raise ConfigError(f"--model: the arm figures need 2 joints, "
                              f"{Path(cfg.model).name} has {arm.n_joints}")


def _alpha_pairs(cfg: ExperimentConfig) -> list[tuple[str, float]]:
    """(method, α) pairs: the α sweep for every method, or Fig. 4's per-method α."""
    if cfg.figure == "4":
        if cfg.alphas is None:
            return [(m, FIG4_ALPHAS[m]) for m in cfg.methods]
        if len(cfg.alphas) == 1:
            return [(m, cfg.alphas[0]) for m in cfg.methods]
        return list(zip(cfg.methods, cfg.alphas, strict=True))
    return [(m, a) for m in cfg.methods for a in sorted(cfg.alphas)]


def build_jobs(cfg: ExperimentConfig) -> list[Job]:
    """Every run of the experiment, in CSV order: method, α, delay, effective, run."""
    jobs: list[Job] = []
    for method, alpha in _alpha_pairs(cfg):
        m = Method.parse(method)
        for delay in cfg.delays:
            if cfg.kind == "arm" and m.delay_aware:
                modes = cfg.effective
            else:
                modes = ("none",)
            for effective in modes:
                for run in range(cfg.runs):
                    if cfg.kind == "wmaze":
                        identity = f"wmaze|{m.name}|{alpha!r}|{int(delay)}|{run}"
                        extra = {"steps": cfg.steps, "eval_every": cfg.eval_every}
                    else:
                        identity = (f"arm|{m.name}|{alpha!r}|{float(delay)!r}|"
                                    f"{float(cfg.jitter)!r}|{effective}|{cfg.state_widths}|{run}")
                        # goal, table size and plant are not in the identity: the same seeds
                        # (start states, exploration) for every protocol, table and plant
                        extra = {"episodes": cfg.episodes, "jitter": float(cfg.jitter),
                                 "effective": effective,
                                 "state_widths": STATE_WIDTHS[cfg.state_widths],
                                 "goal": cfg.goal, "table_size": int(cfg.table_size),
                                 "plant": cfg.plant, "model": cfg.model,
                                 "randomize": bool(cfg.randomize)}
                    jobs.append(Job(index=len(jobs), kind=cfg.kind, method=m.name, lam=m.lam,
                                    alpha=float(alpha), delay=delay, run=run,
                                    seed=derive_seed(cfg.seed, identity), **extra))
    return jobs
