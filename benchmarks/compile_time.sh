#!/usr/bin/env bash
# Compile time of Strata, as a user meets it: g++ -O2, cold (no ccache), on
# the files below; median of --runs runs each, wall seconds and peak RSS.
#
#   benchmarks/compile_time.sh [--runs N] [--breakdown]
#
#   quickstart header-only     examples/quickstart/main.cpp including the headers only
#   quickstart precompiled     the same with STRATA_PRECOMPILED=1 (links strata::precompiled)
#   strata.hpp only            a translation unit that includes strata/strata.hpp and nothing else
#   precompiled library        each of its two translation units (float, double)
#
# --breakdown adds g++'s -ftime-report phases (parsing, template instantiation,
# optimisation and code generation) for the quickstart both ways. Run it on a
# quiet machine: it prints the load average first.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
runs=3
breakdown=0
while [ $# -gt 0 ]; do
  case "$1" in
    --runs) runs="$2"; shift 2 ;;
    --breakdown) breakdown=1; shift ;;
    *) echo "compile_time.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
cxx=${CXX:-g++}
eigen=$(pkg-config --cflags-only-I eigen3 2>/dev/null | sed 's/^-I//; s/ *$//')
eigen=${eigen:-/usr/include/eigen3}
flags=(-std=c++20 -O2 -DNDEBUG -fopenmp -march=native -Iinclude -isystem "$eigen")
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
echo '#include <strata/strata.hpp>' > "$tmp/only.cpp"

echo "compile_time: $($cxx --version | head -n1); $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'); load average $(cut -d' ' -f1-3 /proc/loadavg); $runs runs each, median"
median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
measure() {  # label, extra flags..., source
  local label="$1"; shift
  local secs=() kb=()
  for _ in $(seq "$runs"); do
    /usr/bin/time -f "%e %M" -o "$tmp/t" "$cxx" "${flags[@]}" "$@" -c -o "$tmp/o.o"
    read -r s k < "$tmp/t"
    secs+=("$s"); kb+=("$k")
  done
  printf '  %-28s %6.2f s  %5d MB\n' "$label" "$(printf '%s\n' "${secs[@]}" | median)" \
    "$(( $(printf '%s\n' "${kb[@]}" | median) / 1024 ))"
}
measure "quickstart header-only" examples/quickstart/main.cpp
measure "quickstart precompiled" -DSTRATA_PRECOMPILED=1 examples/quickstart/main.cpp
measure "strata.hpp only" "$tmp/only.cpp"
measure "precompiled library: float" src/precompiled/float.cpp
measure "precompiled library: double" src/precompiled/double.cpp

if [ "$breakdown" = 1 ]; then
  for mode in header-only precompiled; do
    extra=()
    [ "$mode" = precompiled ] && extra=(-DSTRATA_PRECOMPILED=1)
    echo "  -ftime-report, quickstart $mode (wall seconds):"
    "$cxx" "${flags[@]}" "${extra[@]}" -ftime-report -c -o "$tmp/o.o" examples/quickstart/main.cpp 2>&1 \
      | awk '/phase parsing|phase lang. deferred|phase opt and generate|template instantiation|TOTAL/ {
               split($0, f, ":"); gsub(/\( *[0-9]+%\)/, "", f[2]); split(f[2], v, " ")
               printf "    %-28s %s\n", f[1], v[3] }'
  done
fi
