#!/usr/bin/env bash
# Reproduce benchmarks/results: the dataset, the priors, every table at the cpu preset.
#
#   nohup benchmarks/reproduce_tables.sh [--clean] > runs/reproduce.log 2>&1 &
#
# Two modes:
#   (default)  reuse what is there: the committed row records (RESULTS/rows/*.json: a row's metrics and every
#              test sample's score, keyed) are copied into OUT before the first table, and a row whose key
#              they hold is not trained again. On a machine like the one that made them (the same library
#              versions, -c constraints.txt, and the same CPU kernel level) the regenerated data and priors give
#              the same keys, so this retrains nothing and only writes the tables again from those records.
#   --clean    reuse nothing: fresh folders for the data, the priors and the records (defaults under
#              runs/clean/, see below), no committed record copied in, so every prior is built and every row
#              trained and evaluated again. The folders must be new (or empty), or an earlier --clean run's (OUT holds
#              its .reproduce-clean mark): run the same command again to resume an interrupted clean run.
#   --help     this text.
#
# Every step resumes where it stopped: `chord data generate` picks up an existing folder, a
# prior that exists is kept (and a learned one resumes from its checkpoints), and `chord bench`
# reuses every row it has finished (keyed by the resolved config and data) and resumes a killed
# row from its last checkpoint. So after an interruption, run the same command again.
# The row records are also copied into RESULTS/rows/ (in both modes).
# On a 2-core CPU (measured 2026-12-17): data 37 min, DIT priors 4 min each, voxel priors under
# 1.5 min each, G_N 15 min, a G_S row ~17 min with its evaluation. Another 2-core machine (2026-12-20)
# took 48 min for the data and 6-7 min per DIT prior. A 2-core AVX512 machine (2026-12-21) took 20 min for
# the data, 3 min per DIT prior, 8-9 min per DeepSDF prior, 15 min for G_N and ~10 min per G_S row; its data has other bytes (AVX512
# kernels round differently; docs/data_format.md), so it reuses none of the committed records.
# Estimated on the slower machines: Tables B,A,F,D ~4 h, DeepSDF priors ~2 h, Table E ~1.5 h, Table C ~1 h
# (their rows read no G_N maps, so they train no G_N). Nothing else should share the cores (a row slows 2-4x).
#
# Settings by environment: DATA (data/comic6; --clean: runs/clean/comic6), PRIORS (runs/priors; --clean:
# runs/clean/priors), OUT (runs/bench; --clean: runs/clean/bench), RESULTS (benchmarks/results),
# CHORD (.venv/bin/chord), PRESET (cpu),
# STEPS (all: "data dit main seed voxel E deepsdf C spread"; the DeepSDF priors, which only Table C
# reads, are built after the tables that do not need them).
set -euo pipefail
CLEAN=0
for arg in "$@"; do
    case $arg in
        --clean) CLEAN=1 ;;
        -h|--help) sed -n '2,/^set -euo/{/^set -euo/d;s/^# \{0,1\}//;p}' "$0"; exit 0 ;;
        *) echo "reproduce_tables.sh: unknown argument $arg (see --help)" >&2; exit 2 ;;
    esac
done
cd "$(dirname "$0")/.."
MARK=.reproduce-clean
if (( CLEAN )); then
    DATA=${DATA:-runs/clean/comic6}
    PRIORS=${PRIORS:-runs/clean/priors}
    OUT=${OUT:-runs/clean/bench}
    if [[ ! -e "$OUT/$MARK" ]]; then  # not a clean run's folders to resume: they must be new
        for d in "$DATA" "$PRIORS" "$OUT"; do
            if [[ -e "$d" ]] && [[ -n "$(ls -A "$d")" ]]; then
                echo "reproduce_tables.sh --clean: $d exists and was not made by a clean run; move it away or set" \
                     "DATA, PRIORS and OUT to new folders" >&2
                exit 2
            fi
        done
        mkdir -p "$OUT" && touch "$OUT/$MARK"
    fi
fi
DATA=${DATA:-data/comic6}
PRIORS=${PRIORS:-runs/priors}
OUT=${OUT:-runs/bench}
RESULTS=${RESULTS:-benchmarks/results}
CHORD=${CHORD:-.venv/bin/chord}
PRESET=${PRESET:-cpu}
STEPS=${STEPS:-data dit main seed voxel E deepsdf C spread}
CATEGORIES=(mug bottle box knife camera trigger_sprayer)

log() { echo "[$(date '+%F %T')] $*"; }
want() { [[ " $STEPS " == *" $1 "* ]]; }

priors() {  # priors METHOD: build each category's prior of METHOD unless it exists
    local method=$1 c
    mkdir -p "$PRIORS"
    for c in "${CATEGORIES[@]}"; do
        if [[ -f "$PRIORS/${c}_$method.prior" ]]; then continue; fi
        log "prior $c $method"
        "$CHORD" prior build --category "$c" --method "$method" --data "$DATA" --no-progress \
            --out "$PRIORS/${c}_$method.prior" --checkpoint-dir "$PRIORS/ckpt-$method-$c"
    done
}

archive() {  # archive TAG...: the row records, and each table's table.md, results.csv, chart.png, into RESULTS
    local t f
    mkdir -p "$RESULTS/rows"
    for f in "$OUT"/rows/*.json; do
        if [[ -e "$f" ]]; then cp "$f" "$RESULTS/rows/"; fi
    done
    for t in "$@"; do
        if [[ -f "$OUT/$t/results.csv" ]]; then
            mkdir -p "$RESULTS/$t" && cp "$OUT/$t"/{table.md,results.csv,chart.png} "$RESULTS/$t/"
        fi
    done
}

bench() {  # bench TABLES SUFFIX [ARGS...]: one `chord bench` on the shared data, priors and OUT, then archive
    local tables=$1 suffix=$2 t tags=()
    shift 2
    log "bench --table $tables $*"
    "$CHORD" bench --table "$tables" "$@" --data "$DATA" --priors "$PRIORS" --out "$OUT" --preset "$PRESET"
    for t in ${tables//,/ }; do tags+=("$t$suffix"); done
    archive "${tags[@]}"
}

mkdir -p "$OUT/rows"
if (( ! CLEAN )); then
    for f in "$RESULTS"/rows/*.json; do  # the committed records, into a fresh OUT
        if [[ -e "$f" && ! -e "$OUT/rows/${f##*/}" ]]; then cp "$f" "$OUT/rows/"; fi
    done
fi
log "mode: $( (( CLEAN )) && echo "clean (reuses nothing)" || echo "reuse (committed records copied in)"); data $DATA, priors $PRIORS, out $OUT"

if want data; then
    log "data $DATA"
    "$CHORD" data generate --out "$DATA" --categories "$(IFS=,; echo "${CATEGORIES[*]}")" \
        --instances 40 --grasps 1 --views 8 --set split_fractions=0.7,0.1,0.2 style=classic --workers 2 --no-progress
fi
want dit && priors dit
if want main; then
    bench B "" --rows I,I+A+S+P  # the key comparison first (image only against all three awarenesses)
    bench B,A,F,D ""
fi
want seed && bench B -seed1 --seed 1 --rows I,I+A+S+P
want voxel && priors voxel
want E && bench E ""
want deepsdf && priors deepsdf
want C && bench C ""
if want spread; then
    for t in B A C D E; do
        if [[ -f "$OUT/$t/results.csv" ]]; then
            .venv/bin/python benchmarks/bench_spread.py --out "$OUT" --table "$t" --json "$OUT/$t/spread.json"
        fi
    done
fi
log "done"
