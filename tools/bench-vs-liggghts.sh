#!/bin/bash
# calib bench beside LIGGGHTS-PUBLIC 3.8 on the pour cases of shared/bench/liggghts, in one
# window: alternating rounds, LIGGGHTS on P MPI processes then calib on P threads, for
# each size, thread count and skin. Prints particle-steps/s and the ratio per round, then
# the medians over the rounds.
# Needs `liggghts` (and `mpirun` for 2 processes) on PATH (.ci/install-liggghts.sh) and a
# release build of calib.
# usage: tools/bench-vs-liggghts.sh [ROUNDS]
#   env SIZES="2000 10000" (default 2000), THREADS="1 2" (default 1),
#       SKINS="1.0 0.4" (radii; default both), STEPS (default 20000, the inputs'),
#       BENCH_DIR (the inputs; default ../shared/bench/liggghts beside the checkout,
#       else /work/shared/bench/liggghts), CALIB (the binary).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
DIR=${BENCH_DIR:-$ROOT/../shared/bench/liggghts}
[ -d "$DIR" ] || DIR=/work/shared/bench/liggghts
CALIB=${CALIB:-$ROOT/target/release/calib}
STEPS=${STEPS:-20000}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
cd "$WORK"
: > results
for round in $(seq 1 "${1:-3}"); do
  for n in ${SIZES:-2000}; do
    case $n in 2000) in=in.pour_2k ;; 10000) in=in.pour_10k ;; 40000) in=in.pour_40k ;;
      *) echo "no LIGGGHTS input for $n spheres" >&2; exit 1 ;; esac
    # The input fixes its skin; make it a variable (default unchanged).
    sed 's/^neighbor .*/neighbor        ${skin} bin/' "$DIR/$in" > in.pour
    sed -i '0,/^variable/s//variable        skin         index  0.001\nvariable/' in.pour
    for t in ${THREADS:-1}; do
      for skin in ${SKINS:-1.0 0.4}; do
        run=(liggghts)
        [ "$t" -gt 1 ] && run=(mpirun --allow-run-as-root -np "$t" liggghts)
        "${run[@]}" -in in.pour -var nsteps "$STEPS" \
          -var skin "$(python3 -c "print($skin * 0.001)")" -log log < /dev/null > out 2>&1
        loop=$(grep "Loop time" log | tail -1 | awk '{print $4}')
        l=$(python3 -c "print($n * $STEPS / $loop)")
        c=$("$CALIB" bench --particles "$n" --steps "$STEPS" --threads "$t" --skin "$skin" \
          --format json | python3 -c "import json, sys; print(json.load(sys.stdin)['particle_steps_per_s'])")
        python3 -c "print('round $round  spheres $n  threads $t  skin $skin  liggghts %.3e  calib %.3e  ratio %.2f' % ($l, $c, $c / $l))"
        echo "$n $t $skin $l $c" >> results
      done
    done
  done
done
python3 - results <<'PY'
import statistics, sys
rows = {}
for line in open(sys.argv[1]):
    n, t, skin, l, c = line.split()
    rows.setdefault((int(n), int(t), float(skin)), []).append((float(l), float(c)))
for (n, t, skin), v in sorted(rows.items()):
    l = statistics.median(x[0] for x in v)
    c = statistics.median(x[1] for x in v)
    r = statistics.median(x[1] / x[0] for x in v)
    print(f"median  spheres {n}  threads {t}  skin {skin}  liggghts {l:.3e}  calib {c:.3e}"
          f"  ratio {r:.2f}  (of {len(v)})")
PY
