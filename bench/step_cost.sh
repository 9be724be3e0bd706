#!/usr/bin/env bash
# Times one training step of two vapo binaries side by side, one per core, as ratios.
#
#   bench/step_cost.sh BASE_VAPO NEW_VAPO [--rounds R] [--scale K] [-- NEW_ARGS...]
#
# Each round runs `BASE_VAPO bench nn --json --scale K` and `NEW_VAPO bench nn --json --scale K
# NEW_ARGS` at the same time (the order of the two alternates between rounds, default R = 2,
# K = 2), and prints one JSON line per round: both figures of agent_env_step_ms,
# agent_env_step_ms_local_sac, agent_episode_start_ms and sac_update_ms_cpu, and new/base for
# each. NEW_ARGS are `--set` overrides of the new binary's CPU layout (`--set hidden_dim=256`).
# Timings on a shared machine swing: compare the ratios of one round, with nothing else running.
set -euo pipefail

die() {
    echo "bench/step_cost.sh: error: $*" >&2
    exit 1
}

if [[ ${1:-} == -h || ${1:-} == --help ]]; then
    sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'
    exit 0
fi
[[ $# -ge 2 ]] || die "expected BASE_VAPO NEW_VAPO (or --help)"
base=$1
new=$2
shift 2
[[ -x $base ]] || die "base binary '$base' is not an executable file"
[[ -x $new ]] || die "new binary '$new' is not an executable file"
rounds=2
scale=2
new_args=()
while [[ $# -gt 0 ]]; do
    case $1 in
        --rounds) [[ $# -ge 2 ]] || die "--rounds needs a value"; rounds=$2; shift 2 ;;
        --scale) [[ $# -ge 2 ]] || die "--scale needs a value"; scale=$2; shift 2 ;;
        --) shift; new_args=("$@"); break ;;
        *) die "unknown argument '$1' (expected --rounds R, --scale K or -- NEW_ARGS)" ;;
    esac
done

out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for ((round = 1; round <= rounds; round++)); do
    if ((round % 2)); then
        "$base" bench nn --json --scale "$scale" >"$out/base.json" & first=$!
        "$new" bench nn --json --scale "$scale" "${new_args[@]}" >"$out/new.json" & second=$!
    else
        "$new" bench nn --json --scale "$scale" "${new_args[@]}" >"$out/new.json" & first=$!
        "$base" bench nn --json --scale "$scale" >"$out/base.json" & second=$!
    fi
    wait "$first" || die "round $round: a bench failed"
    wait "$second" || die "round $round: a bench failed"
    python3 - "$out/base.json" "$out/new.json" "$round" <<'EOF'
import json, sys
base, new = (json.load(open(path)) for path in sys.argv[1:3])
keys = ["agent_env_step_ms", "agent_env_step_ms_local_sac", "agent_episode_start_ms",
        "sac_update_ms_cpu"]
row = {"round": int(sys.argv[3])}
for key in keys:
    row[key] = {"base": base[key], "new": new[key], "ratio": round(new[key] / base[key], 3)}
print(json.dumps(row))
EOF
done
