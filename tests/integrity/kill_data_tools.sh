#!/usr/bin/env bash
# The data tools killed with SIGKILL at random points, then run again: the
# final folders are byte-identical to an uninterrupted run's, and no staged
# folder, temp file or partial output is left anywhere.
#
#   kill_data_tools.sh GEOLAM_DATA GEOLAM_TEACHER GEOLAM_TOKENIZER GEOLAM_WAM WORK_DIR [KILLS]
#
# The tools: geolam_data generate, geolam_teacher, geolam_tokenizer (folders)
# and geolam_wam cache (one file).
set -euo pipefail
data_bin=$1 teacher_bin=$2 tokenizer_bin=$3 wam_bin=$4 work=$5 kills=${6:-8}
rm -rf "$work"
mkdir -p "$work"
cd "$work"

# One command per tool; each reads the previous one's finished folder. The
# tool replaces the shell (exec), so the pid a kill gets is the tool's.
generate_force() { exec "$data_bin" generate --out world --human 12 --robot 3 --size 48 --seed 5 --threads 1 --force >/dev/null 2>&1; }
generate() { exec "$data_bin" generate --out world --human 12 --robot 3 --size 48 --seed 5 --threads 1 >/dev/null 2>&1; }
teacher() { exec "$teacher_bin" --data world --out teacher --clips-per-episode 8 --seed 2 --threads 1 >/dev/null 2>&1; }
tokenize() { exec "$tokenizer_bin" teacher --out tokens --threads 1 >/dev/null 2>&1; }
cache() { exec "$wam_bin" cache --data world --ev ev.safetensors --out cache.safetensors --batch 4 --threads 1 --no-progress >/dev/null 2>&1; }
run() { ("$@"); }  # in a subshell: exec must not replace this script

fail() { echo "kill_data_tools: $*" >&2; exit 1; }

# Leftovers: anything staged, set aside or half-written.
check_clean() {
  local left
  left=$(find . -name '*.tmp-*' -print)
  [ -z "$left" ] || fail "left behind after $1: $left"
}

# The uninterrupted outputs, kept under ref/.
run generate && run teacher && run tokenize || fail "an uninterrupted run failed"
# The cache's E_v (one optimizer step: the cache only needs a valid encoder).
"$wam_bin" encoder --out ev.safetensors --image-size 48 --steps 1 --batch 2 --threads 1 --no-progress >/dev/null 2>&1 ||
  fail "geolam_wam encoder failed"
run cache || fail "an uninterrupted cache run failed"
check_clean "the uninterrupted runs"
mkdir ref
cp -a world teacher tokens cache.safetensors ref/

RANDOM=17  # the same kill points every run
for tool in generate teacher tokenize cache; do
  out=$tool
  [ "$tool" = generate ] && out=world
  [ "$tool" = tokenize ] && out=tokens
  [ "$tool" = cache ] && out=cache.safetensors
  # How long an uninterrupted run takes, in milliseconds: kills land inside it.
  rm -rf "$out"
  t0=$(date +%s%N)
  run $tool || fail "$tool failed"
  span=$(( ($(date +%s%N) - t0) / 1000000 ))
  [ "$span" -ge 1 ] || span=1
  [ "$tool" = generate ] && span_generate=$span
  killed_inside=0
  for ((i = 0; i < kills; i++)); do
    rm -rf "$out"
    delay_ms=$(( RANDOM % span ))
    $tool &  # a background job is a subshell already: exec replaces it
    pid=$!
    sleep "$((delay_ms / 1000)).$(printf '%03d' $((delay_ms % 1000)))"
    if kill -KILL "$pid" 2>/dev/null; then killed_inside=$((killed_inside + 1)); fi
    wait "$pid" 2>/dev/null || true
    if [ -e "$out" ]; then
      # Killed after the rename: the output must be the whole one.
      diff -r "$out" "ref/$out" >/dev/null || fail "$tool killed at ${delay_ms} ms published an output unlike ref/$out"
    fi
    rm -rf "$out"
    run $tool || fail "$tool failed when run again after a kill at ${delay_ms} ms"
    diff -r "$out" "ref/$out" >/dev/null || fail "$tool run again after a kill at ${delay_ms} ms differs from ref/$out"
    check_clean "$tool killed at ${delay_ms} ms and run again"
  done
  echo "kill_data_tools: $tool: $kills kills within ${span} ms ($killed_inside while it ran), outputs identical, nothing left"
  [ "$killed_inside" -ge 1 ] || fail "$tool: no kill landed while it ran (the run is too short to test)"
done

# --force over the complete dataset, killed at random points: the folder is
# never missing or mixed (the old and the new one are the same bytes here, so
# whichever is in place must equal ref/world).
rm -rf world
cp -a ref/world world
killed_inside=0
for ((i = 0; i < kills; i++)); do
  delay_ms=$(( RANDOM % span_generate ))
  generate_force &
  pid=$!
  sleep "$((delay_ms / 1000)).$(printf '%03d' $((delay_ms % 1000)))"
  if kill -KILL "$pid" 2>/dev/null; then killed_inside=$((killed_inside + 1)); fi
  wait "$pid" 2>/dev/null || true
  [ -d world ] || fail "generate --force killed at ${delay_ms} ms left no dataset folder"
  diff -r world ref/world >/dev/null || fail "generate --force killed at ${delay_ms} ms left a folder unlike ref/world"
done
run generate_force || fail "generate --force failed"
diff -r world ref/world >/dev/null || fail "generate --force differs from ref/world"
check_clean "generate --force killed and run again"
echo "kill_data_tools: generate --force: $kills kills ($killed_inside while it ran), the dataset always whole, nothing left"
