#!/usr/bin/env bash
# Create the peer venv (.venv at the repository root) that the peer tests use.
# Without it those tests skip with a message; .ci/run creates it and makes them required.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
python3 -m venv "$root/.venv"
"$root/.venv/bin/pip" install --quiet --disable-pip-version-check -r "$root/tests/peers/requirements.txt"
echo "peer venv ready: $root/.venv"
