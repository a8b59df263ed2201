#!/usr/bin/env bash
# Whether two vanspr builds fly the same: every run of the seed-replica and lost suites (tight
# with vision, against the range world) and twelve known-points straight runs (landmarks) are
# simulated once with the first build, flown with each, and their nav.csv, states.csv,
# covariance.csv and updates.csv compared byte for byte. For a change that must not change
# behaviour (a refactor): build the old revision, copy its target/release/vanspr aside, build
# the new one, then
#
#   scripts/same-flights.sh OLD/vanspr target/release/vanspr [WORK]
#
# WORK (default build/same-flights) keeps the logs, so a second comparison against the same
# old build simulates nothing. About 40 minutes on two cores the first time, 25 after.
set -euo pipefail
cd "$(dirname "$0")/.."
old=$(realpath "$1")
new=$(realpath "$2")
work=${3:-build/same-flights}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
world=build/range.vw
[ -f "$world" ] || target/release/vworld build worlds/range/range.toml -o "$world"
logs=$work/logs
mkdir -p "$logs/points"

for suite in seed-replica lost-approach lost-cruise; do
  [ -f "$logs/$suite/suite.json" ] || "$old" sim --quiet "scenarios/$suite.toml" --out "$logs/$suite"
done

# The known-points straight suite's profiles, latencies and turbulence (crates/bench's
# straight_points), one seed each.
profiles=(
  'cruise140|kind = "cruise"\nagl_ft = 2000.0\nairspeed_kt = 140.0\nduration_s = 60.0\n'
  'cruise190|kind = "cruise"\nagl_ft = 500.0\nairspeed_kt = 190.0\nduration_s = 60.0\n'
  'descent235|kind = "approach"\nairspeed_kt = 235.0\ndescent_deg = 8.0\nlevel_s = 5.0\n'
)
k=0
for profile in "${profiles[@]}"; do
  for latency in thesis fixed50; do
    case $latency in
      thesis) latency_keys='' ;;
      fixed50) latency_keys='latency_mean_s = 0.05\nlatency_jitter_s = 0.0\nlatency_flight_sigma_s = 0.0\n' ;;
    esac
    for turbulence in none light; do
      k=$((k + 1))
      name=${profile%%|*}-$latency-$turbulence
      seed=$((5000 + k))
      [ -d "$logs/points/$name" ] && continue
      printf "format = \"vanspr-scenario/1\"\nname = \"%s\"\nseed = %s\n[profile]\nlat_deg = 35.68\nlon_deg = -120.75\nground_h_m = 250.0\ntrack_deg = %s.0\nturbulence = \"%s\"\n${profile#*|}[imu]\ngrade = \"hg1700\"\n[landmarks]\n${latency_keys}" \
        "$name" "$seed" $((seed * 67 % 360)) "$turbulence" > "$logs/points/$name.toml"
      "$old" sim --quiet --out "$logs/points/$name" "$logs/points/$name.toml"
    done
  done
done

fly_all() { # binary, output folder
  for suite in seed-replica lost-approach lost-cruise; do
    for log in "$logs/$suite"/*/; do
      out=$2/$suite-$(basename "$log")
      [ -f "$out/summary.json" ] || "$1" fly --quiet --log "$log" --world "$world" --out "$out"
    done
  done
  for log in "$logs/points"/*/; do
    out=$2/points-$(basename "$log")
    [ -f "$out/summary.json" ] || "$1" fly --quiet --log "$log" --update landmarks --out "$out"
  done
}
fly_all "$old" "$work/old"
rm -rf "$work/new"
fly_all "$new" "$work/new"

runs=0
differ=0
for run in "$work/old"/*/; do
  name=$(basename "$run")
  runs=$((runs + 1))
  for file in nav.csv states.csv covariance.csv updates.csv; do
    if ! cmp -s "$run/$file" "$work/new/$name/$file"; then
      echo "differs: $name/$file"
      differ=$((differ + 1))
    fi
  done
done
echo "$runs runs flown by both builds; $differ files differ"
[ "$differ" -eq 0 ]
