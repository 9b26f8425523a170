#!/usr/bin/env bash
# Gradescope runs this once, as root, when it builds the autograder's image (Ubuntu).
# It installs bubblewrap (the sandbox student code runs in), a Python of 3.11 or later,
# and the grader's pinned packages into /autograder/venv, then collects the expert's
# demonstrations the checks train on, so that no submission pays for them.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="${GRADESCOPE_ROOT:-/autograder}"

export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq bubblewrap util-linux coreutils python3 python3-venv >/dev/null
apt-get install -y -qq python3.11 python3.11-venv >/dev/null 2>&1 || true  # the pins' own Python, where offered

python=""
for candidate in python3.11 python3.12 python3.13 python3; do
  if command -v "$candidate" >/dev/null 2>&1 &&
     "$candidate" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
    python="$candidate"; break
  fi
done
if [ -z "$python" ]; then
  echo "setup.sh: the grader needs Python 3.11 or later; choose the Ubuntu 24.04 base image in the autograder settings" >&2
  exit 1
fi

"$python" -m venv "$root/venv"
"$root/venv/bin/python" -m pip install --quiet --upgrade "pip>=24"
"$root/venv/bin/python" -m pip install --quiet -r "$here/requirements.txt"

# The sandbox runs student code as uid 65534 and shows it the grader's files read-only.
chmod -R a+rX "$here" "$root/venv"

cd "$here"
FLAPPY_CACHE_DIR="$root/flappy-cache" "$root/venv/bin/python" -m autograder.classroom.gradescope warm
