# Times PyTorch inference of the peer NeRF (untrained weights: speed does not depend on them)
# on every view of a split; runs peer_nerf.py's own code with its final print replaced.
import sys, time
src = open("/work/shared/peers/peer_nerf.py").read()
marker = 'print(json.dumps({"steps": a.steps'
assert marker in src
src = src.replace(marker, 'T = time.time(); _p = evaluate(); _dt = time.time() - T; print(json.dumps({"peer_eval_sec": round(_dt, 3), "views": len(timg), "ms_per_image": round(1000 * _dt / len(timg), 1), "H": H, "W": W})); ' + marker, 1)
sys.argv = ["peer_nerf.py"] + sys.argv[1:]
exec(compile(src, "peer_nerf.py", "exec"))
