# `bash bench/gpu/step.sh warp [PARTS]` (setup.sh already sourced): the MuJoCo Warp measurements of
# issue 23, most valuable first, each part's figures printed as soon as it ends (its log in $OUT).
#   physics  raw env steps/s at 8192 envs on MJWarp, the env's stepping model with per-env designs
#   jax      the same raw figure on MJX-JAX (the env's unrolled step), for the ratio on this card
#   agree    bench/backend_agreement.py: the walk check's 20 designs on MJX-JAX then MJWarp (walks,
#            loops < 1 mm, task-1 CoT within 2 %), its JSON in $OUT
#   train    `dogger train --preset paper --backend warp` for 120 s: compile time and steady rate
#   trainjax the same on MJX-JAX, right after, for the like-for-like ratio
#   latency  one selection episode (1000 steps) at B = 20 and 450 on MJX-JAX then MJWarp
#   select   1000 task-1 trials on MJWarp, 500 random + 500 TPE (bench/selection_time.py)
# A part whose budget would take the call past 570 s is skipped, and named with the call to run it.
set -u
parts=${1:-physics,jax,agree}
out=${2:-${OUT:-/tmp/out}}
if [ ! -d /tmp/site_warp/warp ]; then
  echo "warp-lang is not installed on this machine (/tmp/site_warp): run bash bench/gpu/step.sh warp_piece N" \
       "for N = 1, 2, 3 first (carry .whl_warp/partN), on this warm machine"; exit 4
fi
export PYTHONPATH=/tmp/site_warp:$PYTHONPATH
# JAX takes 75 % of the GPU's memory by default; leave Warp room for its own buffers and graphs
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-0.6}
python3 -c "import warp, mujoco; print('warp-lang', warp.__version__, 'mujoco', mujoco.__version__)" 2>&1 | tail -1
declare -A budget=([physics]=200 [jax]=130 [agree]=300 [train]=190 [trainjax]=190 [latency]=300 [select]=300)
limit=570
rc=0
show() {  # the figures of a part's log, without the warnings
  grep -v -i -e "warn" -e "failed to import" -e "^Module " "$1" | tail -"${2:-12}"
}
IFS=, read -r -a todo <<< "$parts"
for part in "${todo[@]}"; do
  b=${budget[$part]:-}
  if [ -z "$b" ]; then
    echo "unknown part $part; allowed: physics, jax, agree, train, trainjax, latency, select"; rc=2; continue
  fi
  if [ $((SECONDS + b)) -gt $limit ]; then
    echo "== $part skipped: ${b} s would pass this call's ${limit} s; run: bash bench/gpu/step.sh warp $part"
    rc=5; continue
  fi
  log="$out/warp_$part.log"
  echo "== $part (up to ${b} s, at ${SECONDS} s of the call)"
  case $part in
    physics) VARIANTS=env BATCHES=8192 timeout $b python3 bench/mjx_throughput.py --backend warp > "$log" 2>&1 ;;
    jax)     VARIANTS=env BATCHES=8192 timeout $b python3 bench/mjx_throughput.py --backend jax > "$log" 2>&1 ;;
    agree)   timeout $b python3 bench/backend_agreement.py codesign/policies/universal --backends jax,warp \
               --json "$out/warp_agree.json" > "$log" 2>&1 ;;
    train|trainjax)
             be=warp; [ $part = trainjax ] && be=jax
             rm -rf runs/gpu_$be
             timeout $b python3 -m codesign train --preset paper --config bench/gpu_paper.toml --backend $be \
               --out runs/gpu_$be --time-limit 120 > "$log" 2>&1 ;;
    latency) timeout $b python3 bench/episode_latency.py codesign/policies/universal --batches 20,450 --steps 1000 \
               --backend jax,warp > "$log" 2>&1 ;;
    select)  timeout $b python3 bench/selection_time.py codesign/policies/universal --task task1 --trials 1000 \
               --storage journal --modes large --large-batch 500 --startup 500 --backend warp > "$log" 2>&1 ;;
  esac
  r=$?
  show "$log"
  echo "== $part: exit $r after ${SECONDS} s of the call"
  [ $r -ne 0 ] && rc=$r
done
exit $rc
