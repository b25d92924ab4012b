import importlib.util, json, sys
which = sys.argv[1]
if which == 'before':
    s = importlib.util.spec_from_file_location('lb', '/tmp/learning_before.py'); m = importlib.util.module_from_spec(s); s.loader.exec_module(m)
else:
    from delay_rl_ros.bench.speed import learning as m
from delay_rl_ros.core.warmup import warmup
warmup()
M = ("dSARSA(0.92)", "SARSA(0.92)+aug", "dSARSA(0.92)+hyb")
out = {k: [] for k in M + ("wmaze", "live", "floor")}
m._arm(M[0], 50); m._wmaze(20000); m._live(300)
for _ in range(5):
    for k in M:
        out[k].append(m._arm(k, 500))
    out["wmaze"].append(m._wmaze(200_000))
    out["live"].append(m._live(3000) * 1e6)
    out["floor"].append(m._floor(200_000) * 1e6)
print(json.dumps({"side": which} | out))
