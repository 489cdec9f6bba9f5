#!/usr/bin/env bash
# The package as a user installs it: the wheel built from this clone, installed in a fresh venv
# outside the clone (pip's cache, filled by setup.sh, keeps it fast), run from an empty folder:
# 'fsactors missions' must list the six missions and 'fsactors start --mission acceleration'
# must complete. Prints the seconds it took.
set -euo pipefail
cd "$(dirname "$0")/.."
start=$SECONDS
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
.venv/bin/python -m pip wheel -q --no-deps --no-build-isolation . -w "$work/dist"
python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install -q "$work"/dist/fsactors-*.whl
mkdir "$work/empty" "$work/ray"
cd "$work/empty"
missions=$("$work/venv/bin/fsactors" missions | awk '{print $1}' | tr '\n' ' ')
if [ "$missions" != "acceleration autocross ebs_test inspection skidpad trackdrive " ]; then
  echo "wheel: 'fsactors missions' listed: $missions" >&2
  exit 1
fi
RAY_TMPDIR="$work/ray" "$work/venv/bin/fsactors" start --mission acceleration --quiet \
  --no-record --out run >/dev/null
echo "wheel: installed in a fresh venv, six missions, acceleration completed ($((SECONDS - start)) s)"
