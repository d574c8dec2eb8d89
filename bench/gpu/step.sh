# The GPU measurements still owed, one step per lent-machine command (each fits its 10 minutes with
# slack; logs go into $OUT, which comes back even when a command is killed). Run on the machine as
#   bash bench/gpu/step.sh STEP        (carry .whl and .anchors, and .whl_anchor for go1 and physics:
#                                        the two wheel folders no longer fit one call beside the
#                                        checkout, so carry .whl in an earlier call on the same warm
#                                        machine; see docs/benchmarks.md)
# Steps, in the order to run them (one after another on one warm machine for back-to-back figures):
#   latency    one selection episode (1000 steps) at B = 20 and 450: ours with the env's step,
#              with mjx.step's solver loop, then the anchor's mjx_latency.py                 (~300 s)
#   physics    raw MJX env steps/s of ours (env, env_loop, universal) and of the anchor's connect (~250 s)
#   go1        the Playground Go1 anchor, 50M steps: its steady env steps/s                    (~320 s)
#   train      our `paper` training for 240 s: compile time and steady env steps/s            (~320 s)
#   select     1000 task-1 trials: 500 random + 500 TPE; 100 + 2 x 450; the thesis scheme (2 rounds);
#              500 + 500 again with the compiled programs cached                          (~480 s)
#   study      the paper study with the shipped policy, 440 s (STUDY_LIMIT) at a time, the two tasks'
#              selections side by side (--parallel-tasks); repeat until done (unpack the returned
#              paper_study.tgz here; carry runs/paper_study, and runs/.jax_cache while it is small).
#              STUDY_TASK=task2: that task's selection only, returned as paper_study_task2.tgz (its
#              Optuna storage) while another machine selects the other task in its own copy
#   warp_piece N  MuJoCo Warp's warp-lang, piece N (carry .whl_warp/partN only, made by
#              bench/gpu/warp_wheels.sh: 2 pieces with today's checkout): kept in /tmp/warp_parts/;
#              the last piece joins them, checks the sha256 and unpacks warp-lang into /tmp/site_warp (~20 s)
#   warp [PARTS]  the backend measurements (bench/gpu/warp_measure.sh), figures printed as each part
#              ends (needs the pieces unpacked; carry .whl unless an earlier call on this warm machine
#              installed it): PARTS, a comma list, default physics,jax,agree; also train, trainjax,
#              latency, select; a part that would not fit this call's 570 s is skipped and named (<= 570 s)
set -u
step=${1:?usage: bash bench/gpu/step.sh latency|physics|go1|train|select|study|warp_piece N|warp [PARTS]}
out=${OUT:-/tmp/out}
mkdir -p "$out"
if [ "$step" = warp_piece ]; then   # no wheels needed: this only moves a piece of warp-lang
  bash bench/gpu/warp_piece.sh "${2:-}" 2>&1 | tee "$out/warp_piece_${2:-}.log"; exit "${PIPESTATUS[0]}"
fi
. bench/gpu/setup.sh > "$out/setup.log" 2>&1 || { cat "$out/setup.log"; exit 3; }
case $step in
  warp)    bash bench/gpu/warp_measure.sh "${2:-physics,train,jax,walk}" "$out"; exit $? ;;
  latency) timeout 540 python3 bench/episode_latency.py codesign/policies/universal --batches 20,450 --steps 1000 \
             --step unrolled,loop --anchor .anchors/mjx_latency.py > "$out/latency.log" 2>&1 ;;   # flat, flat_ls: +50-80 s each
  physics) VARIANTS=env,env_loop,universal timeout 540 python3 bench/mjx_throughput.py --anchor .anchors/mjx_throughput.py \
             > "$out/physics.log" 2>&1 ;;
  go1)     timeout 540 python3 .anchors/playground_go1_train.py 50e6 > "$out/go1.log" 2>&1 ;;
  train)   rm -rf runs/gpu_rate
           timeout 540 python3 -m codesign train --preset paper --config bench/gpu_paper.toml --out runs/gpu_rate \
             --time-limit 240 > "$out/train.log" 2>&1 ;;
  select)  sel="python3 bench/selection_time.py codesign/policies/universal --task task1 --trials 1000 --storage journal
                --step ${STEP:-unrolled}"   # STEP: the env step variant (bench/step_variants.py)
           # a fresh compilation cache: the first two studies compile cold (and fill it); the third
           # repeats the first as a second `dogger select` would run it, its programs cached
           export JAX_COMPILATION_CACHE_DIR=/tmp/select_jax_cache; rm -rf "$JAX_COMPILATION_CACHE_DIR"
           { timeout 220 $sel --modes large --large-batch 500 --startup 500   # two rounds: 500 random, 500 TPE
             timeout 320 $sel --large-batch 450 --thesis-rounds 2
             echo "again, compiled programs from the cache:"
             timeout 160 $sel --modes large --large-batch 500 --startup 500; } > "$out/select.log" 2>&1 ;;
  study)   if [ -d runs/paper_study ]; then what="resume runs/paper_study"
           else what="run bench/gpu_paper_study.toml --out runs/paper_study"; fi
           export JAX_COMPILATION_CACHE_DIR=$PWD/runs/.jax_cache   # compiled episodes, carried too
           limit=${STUDY_LIMIT:-440}   # seconds of study per command; a round may end up to ~60 s past it
           stamp='import sys, time; t0 = time.monotonic()
for line in sys.stdin: print(f"{time.monotonic() - t0:7.1f} {line}", end="", flush=True)'
           if [ -n "${STUDY_TASK:-}" ]; then   # this task's selection only (the others run elsewhere)
             timeout $((limit + 100)) python3 -m codesign.study.select_worker runs/paper_study \
               runs/paper_study/.partial/select "$STUDY_TASK" --time-limit "$limit" 2>&1 \
               | python3 -u -c "$stamp" > "$out/study.log"; r=${PIPESTATUS[0]}
             tar czf "$out/paper_study_$STUDY_TASK.tgz" runs/paper_study/.partial/select/"$STUDY_TASK".db* \
               $( [ -d runs/.jax_cache ] && echo runs/.jax_cache )
             exit $r
           fi
           timeout $((limit + 100)) python3 -m codesign study $what --time-limit "$limit" --parallel-tasks 2>&1 \
             | python3 -u -c "$stamp" > "$out/study.log"; r=${PIPESTATUS[0]}   # lines stamped in seconds
           # bring the folder back (carry it to the next machine; print files are rebuilt on resume)
           tar czf "$out/paper_study.tgz" --exclude='*.stl' --exclude='*.3mf' --exclude='*.step' runs/paper_study \
             $( [ -d runs/.jax_cache ] && echo runs/.jax_cache )
           (exit $r) ;;
  *) echo "unknown step $step; allowed: latency, physics, go1, train, select, study, warp_piece, warp"; exit 2 ;;
esac
rc=$?
grep -v -i -e "warn" -e "failed to import" "$out/$step.log" | tail -25
exit $rc
