"""The modules the exit line of ``egress calibrate --trajectories`` passes (issue 24's measure).

    python3 docs/calibrate_path.py TREE [DEPTH]     # TREE: a checkout, e.g. .

Calls into egress functions are recorded while calibrate_trajectories runs, DEPTH levels of egress
calls below it (imports and comprehensions left out); consecutive calls within one module are one
stay. Prints the path with the functions, the stays and the returns to a module already left."""
import sys, os
tree = sys.argv[1]; depth_max = int(sys.argv[2]) if len(sys.argv) > 2 else 2
sys.path.insert(0, tree)
from comparison.calibrate import own_data
data = os.path.join(tree, "comparison/data/pedestrian_bottleneck/wuppertal2018_030_c_56_h0.txt")
path, stack = [], []
def prof(frame, event, arg):
    code = frame.f_code
    if event == "call":
        m = frame.f_globals.get("__name__", "")
        egress = m.split(".")[0] in ("comparison", "discrete", "continuum")
        skip = code.co_name.startswith("<") or not egress or code.co_name == "__create_fn__"
        if stack and stack[-1] is None:  # inside an import or a comprehension: not the data's path
            stack.append(None); return
        if skip:
            stack.append("x" if not egress else None); return
        d = sum(1 for s in stack if s not in (None, "x"))
        if 1 <= d <= depth_max:
            path.append((m, code.co_name))
        stack.append(m)
    elif event == "return" and stack:
        stack.pop()
sys.setprofile(prof)
own_data.calibrate_trajectories(data, exit_line=(-0.5, 0, 0.5, 0), members=2, n_bootstrap=0, sensitivity=False)
sys.setprofile(None)
stays = []
for m, f in path:
    if stays and stays[-1][0] == m:
        stays[-1][1].append(f)
    else:
        stays.append((m, [f]))
mods = [m for m, _ in stays]
returns = sum(1 for i, m in enumerate(mods) if m in mods[:i])
print(" -> ".join(f"{m.replace('comparison.', '')}[{','.join(dict.fromkeys(fs))}]" for m, fs in stays))
print(f"stays {len(stays)} in {len(set(mods))} modules; returns to a module already left: {returns}")
