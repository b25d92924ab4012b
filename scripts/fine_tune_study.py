"""Fine-tuning from a greedy offline policy on a plant that differs from the model: what it
costs while it runs and what the greedy policy gains (docs/TRAINING.md, "Fine-tuning").

    python scripts/fine_tune_study.py OUT_DIR [EPISODES]

Per seed: train the default learner offline (the paper's arm, τ = 0.74, EPISODES episodes),
then 10 plant-minutes on the MuJoCo paper arm with ``bench.plants.REAL_ARM``'s knobs through
learner_node's own loop (``experiments.fine_tune``): greedy (train off), fine-tuning at
(ε, α) = (0.05, 0.4), (0.01, 0.4), (0.05, 0.1), and from scratch; each fine-tuned checkpoint
and the offline one are then run greedy for 3 minutes from the same start states. Writes
OUT_DIR/fine_tune_study.json.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

from delay_rl_ros.core.live.checkpoint import save_checkpoint
from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS
from delay_rl_ros.core.plants import PAPER_ARM_MODEL, REAL_ARM, make_engine
from delay_rl_ros.experiments.delays import constant_delay
from delay_rl_ros.experiments.fine_tune import fine_tune
from delay_rl_ros.experiments.train import TrainSpec, checkpoint_of, train_run

SEEDS = (0, 1, 2)
MINUTES = 10
EVAL_MINUTES = 3


def real_arm():
    return make_engine("mujoco", PAPER_ARM_MODEL, knobs=REAL_ARM)


def main() -> None:
    out = Path(sys.argv[1])
    episodes = int(sys.argv[2]) if len(sys.argv) > 2 else 20000
    out.mkdir(parents=True, exist_ok=True)
    rows: dict[str, list] = {}
    t0 = time.time()
    for seed in SEEDS:
        spec = TrainSpec(dict(LEARNER_DEFAULTS), constant_delay(0.037), episodes=episodes,
                         seed=seed, eval_episodes=100)
        res, learner = train_run(spec)
        ckpt = out / f"offline{seed}.ckpt"
        save_checkpoint(ckpt, checkpoint_of(learner, spec, res))
        sessions = {
            "greedy_nominal_plant": ({"train": False}, ckpt, make_engine("analytic")),
            "greedy_real_arm": ({"train": False}, ckpt, real_arm()),
            "finetune_eps0.05_alpha0.4": ({"train": True, "epsilon": 0.05}, ckpt, real_arm()),
            "finetune_eps0.01_alpha0.4": ({"train": True, "epsilon": 0.01}, ckpt, real_arm()),
            "finetune_eps0.05_alpha0.1": ({"train": True, "epsilon": 0.05, "alpha": 0.1}, ckpt,
                                          real_arm()),
            "scratch_eps0.05_alpha0.4": ({"train": True, "epsilon": 0.05}, None, real_arm()),
        }
        for name, (params, start, engine) in sessions.items():
            save = out / f"{name}{seed}.ckpt" if params.get("train") else None
            r = fine_tune(params, start, MINUTES * 60.0, engine, seed=seed, save_to=save)
            judged = save if save is not None else (
                start if name == "greedy_real_arm" else None)
            after = None
            if judged is not None:  # greedy on the real arm, the same starts for every policy
                g = fine_tune({"train": False}, judged, EVAL_MINUTES * 60.0, real_arm(),
                              seed=100 + seed)
                after = float(np.mean(g.returns))
            rows.setdefault(name, []).append({
                "seed": seed, "blocks_2min": [float(np.mean(b))
                                              for b in np.array_split(r.returns, 5)],
                "greedy_after": after, "episodes": len(r.returns), "wall_s": r.wall_seconds,
                "goal_steps_mean": float(np.mean(r.goal_steps)),
                "offline_greedy_eval": res.eval_mean})
            print(seed, name, [round(b, 1) for b in rows[name][-1]["blocks_2min"]], after,
                  flush=True)
    (out / "fine_tune_study.json").write_text(json.dumps(rows, indent=1))
    print(f"total {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
