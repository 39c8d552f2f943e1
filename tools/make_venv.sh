#!/usr/bin/env bash
# Create the project venv with the best Python available: 3.12 (Jazzy's) first, then 3.11.
# Usage: tools/make_venv.sh DIR
set -euo pipefail
dir=${1:?usage: make_venv.sh DIR}

candidates=()
for v in 3.12 3.11; do
  candidates+=("python$v")
  for p in "$HOME"/.pyenv/versions/"$v".*/bin/python"$v" /usr/bin/python"$v" /usr/local/bin/python"$v"; do
    [ -x "$p" ] && candidates+=("$p")
  done
done
candidates+=(python3)

for c in "${candidates[@]}"; do
  exe=$(command -v "$c" 2>/dev/null) || continue
  # pyenv shims exist for versions that are not selected: ask the interpreter itself.
  ver=$("$exe" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null) || continue
  case "$ver" in
    3.12|3.11)
      "$exe" -c 'import venv, ensurepip' 2>/dev/null || continue
      echo "make_venv: using $exe (Python $ver)"
      "$exe" -m venv "$dir"
      exit 0 ;;
  esac
done
echo "make_venv: no Python 3.12 or 3.11 with venv found; install python3.12 (or 3.11) and python3-venv" >&2
exit 1
