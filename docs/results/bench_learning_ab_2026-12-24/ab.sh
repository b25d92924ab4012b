#!/bin/bash
# interleaved A/B of the learning-step suite: before (d114d4c) and after (main)
export DELAY_RL_VENV=/work/main/.venv
. /work/main/scripts/env.sh
out=/tmp/ab; mkdir -p $out
for i in 1 2 3 4; do
  (cd /work/wt/before && PYTHONPATH=/work/wt/before python -c "
import importlib.util, json, sys
s = importlib.util.spec_from_file_location('lb', '/tmp/learning_before.py'); m = importlib.util.module_from_spec(s); s.loader.exec_module(m)
json.dump(m.run(), open('$out/before_$i.json', 'w'))")
  (cd /work/main && PYTHONPATH=/work/main python -c "
import json
from delay_rl_ros.bench.speed import learning
json.dump(learning.run(), open('$out/after_$i.json', 'w'))")
  uptime >> $out/uptime.txt
done
