# Sourced by the one-run-per-row scripts (ablation_fusion.sh, protocol_dev.sh): run NAME ARGS...
# runs train.py once into $OUT/NAME with the row's arguments, then the shared ${BASE[@]}.
# A finished row is skipped; two copies of a script share the rows, each claiming a row first.
run() {
  local name=$1; shift
  if [ -f "$OUT/$name/metrics.json" ]; then echo "== $name: done"; return; fi
  mkdir "$OUT/.claim-$name" 2>/dev/null || { echo "== $name: taken by another copy"; return; }
  echo "== $name: $*"
  # the row's own arguments first (a --config FILE among them), then the shared ones
  "$PY" train.py "$@" out="$OUT/$name" "${BASE[@]}" > "$OUT/$name.log" 2>&1 || { echo "!! $name failed (see $OUT/$name.log)"; return 0; }
}
