#!/usr/bin/env bash
# Measures vapo's simulator against PyBullet on the same machine, back to back, as ratios.
#
#   bench/compare_sim.sh [--seconds S] [--scale K]
#
# Runs `vapo bench sim --json --scale K` (default K = 4, about 6 s), then
# bench/pybullet_reference.py --seconds S (default 24, about 26 s), and prints one JSON line
# {"vapo": {...}, "pybullet": {...}, "ratios": {...}, "load_average": {...}} where each ratio
# is how many times faster vapo is: vapo/pybullet for steps per second, pybullet/vapo for
# milliseconds per render. Timings on a shared machine swing, so compare ratios from one run.
#
# Needs `cargo build --release` first (the binary is looked up in $CARGO_TARGET_DIR, else
# target/) and the venv python made by scripts/setup with pybullet installed
# ($VAPO_PYTHON overrides it).
set -euo pipefail

die() {
    echo "bench/compare_sim.sh: error: $*" >&2
    exit 1
}

seconds=24
scale=4
while [[ $# -gt 0 ]]; do
    case $1 in
        --seconds) [[ $# -ge 2 ]] || die "--seconds needs a value"; seconds=$2; shift 2 ;;
        --scale) [[ $# -ge 2 ]] || die "--scale needs a value"; scale=$2; shift 2 ;;
        -h | --help) sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) die "unknown argument '$1' (expected --seconds S or --scale K)" ;;
    esac
done

repo_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo_root"
vapo=${CARGO_TARGET_DIR:-target}/release/vapo
python=${VAPO_PYTHON:-${VAPO_HOME:-$HOME/.cache/vapo}/torch-2.15.0/bin/python}
[[ -x $vapo ]] || die "no vapo binary at $vapo; run 'cargo build --release' first"
[[ -x $python ]] || die "no python at $python; run scripts/setup (or set VAPO_PYTHON)"

load_before=$(cut -d' ' -f1-3 /proc/loadavg)
vapo_json=$("$vapo" bench sim --json --scale "$scale" | tail -n 1)
pybullet_json=$("$python" bench/pybullet_reference.py --seconds "$seconds" | tail -n 1)
load_after=$(cut -d' ' -f1-3 /proc/loadavg)

"$python" - "$vapo_json" "$pybullet_json" "$load_before" "$load_after" <<'EOF'
import json
import sys

vapo, pybullet = (json.loads(text) for text in sys.argv[1:3])
# (ratio name, vapo key, pybullet key, whether larger is faster). PyBullet never lets bodies
# sleep by default, so vapo with all bodies awake against it is the like-for-like figure.
RATIOS = (
    ("physics_steps_per_s", "physics_steps_per_s", "physics_steps_per_s", True),
    ("physics_steps_per_s_all_awake", "physics_steps_per_s_all_awake", "physics_steps_per_s",
     True),
    ("physics_steps_per_s_vs_mesh_objects", "physics_steps_per_s",
     "physics_steps_per_s_mesh_objects", True),
    ("render_static_ms", "render_static_ms", "render_static_ms", False),
    ("render_gripper_ms", "render_gripper_ms", "render_gripper_ms", False),
)
ratios = {}
for name, vapo_key, pybullet_key, higher_is_faster in RATIOS:
    for side, summary, key in (("vapo", vapo, vapo_key), ("pybullet", pybullet, pybullet_key)):
        if key not in summary:
            sys.exit(f"bench/compare_sim.sh: error: the {side} summary has no '{key}'")
    ratio = vapo[vapo_key] / pybullet[pybullet_key]
    ratios[name] = ratio if higher_is_faster else 1.0 / ratio
load = dict(zip(("before", "after"), ([float(x) for x in s.split()] for s in sys.argv[3:5])))
print(json.dumps(dict(vapo=vapo, pybullet=pybullet, ratios=ratios, load_average=load)))
EOF
