#!/usr/bin/env bash
# Run one command of the project on a remote GPU machine without network access, where the
# Python packages the project needs and the machine lacks (mujoco, mujoco-mjx, tyro,
# tensorboardX and their own needs) are carried as wheels in .whl/ at the checkout's root.
#
#   experiments/tools/remote_gpu.sh [-o DIR] [-n NAME] [-f PATH]... [-x PATTERN]... -- COMMAND [ARG]...
#
#   -o DIR      where the outputs go (default: $OUT if set, else ./remote_out)
#   -n NAME     base name of the two records below (default: run)
#   -f PATH     a file or folder COMMAND writes, copied into DIR once it ends (repeatable);
#               a folder arrives as DIR/<its name>.tgz
#   -x PATTERN  leave files matching PATTERN out of those archives (repeatable; e.g. -x state
#               keeps a run directory's full train state, replay buffer included, behind)
#
# What it does, from the checkout's root:
#   1. installs every .whl/*.whl into $SITE (default /tmp/site) with pip, offline and without
#      dependency resolution, and puts $SITE and the checkout on PYTHONPATH;
#   2. writes DIR/NAME.env.txt: the date, nvidia-smi's GPU name, memory and driver, and the
#      versions of Python, JAX, jaxlib and MuJoCo that the command will import;
#   3. runs COMMAND with PYTHONUNBUFFERED=1, its output going to the terminal and to
#      DIR/NAME.log;
#   4. copies each -f PATH into DIR, and exits with COMMAND's exit status.
#
# The wheels are fetched beforehand on a machine with network access (docs/history.md, "How
# the experiments were run", gives the pip line). Example, the gpu preset's time to accuracy:
#
#   experiments/tools/remote_gpu.sh -n tta_s1 -f /tmp/tta_s1.json -f /tmp/tta-run -x state -- \
#     python3 -m experiments.baselines.time_to_accuracy gpu --budget-s 300 --seed 1 \
#       --run-dir /tmp/tta-run --out /tmp/tta_s1.json
set -uo pipefail

usage() { sed -n '2,/^set /p' "$0" | sed '$d; s/^# \{0,1\}//' >&2; exit 2; }

root=$(cd "$(dirname "$0")/../.." && pwd)
dest=${OUT:-$root/remote_out}
name=run
keep=()
excludes=()
while getopts "o:n:f:x:h" opt; do
  case $opt in
    o) dest=$OPTARG ;;
    n) name=$OPTARG ;;
    f) keep+=("$OPTARG") ;;
    x) excludes+=("--exclude=$OPTARG") ;;
    *) usage ;;
  esac
done
shift $((OPTIND - 1))
[ "${1:-}" = "--" ] && shift
[ $# -ge 1 ] || { echo "remote_gpu.sh: no COMMAND given" >&2; usage; }

py=${PYTHON:-python3}
site=${SITE:-/tmp/site}
mkdir -p "$dest"
cd "$root" || exit 2

shopt -s nullglob
wheels=(.whl/*.whl)
if [ ${#wheels[@]} -gt 0 ]; then
  "$py" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target "$site" "${wheels[@]}" || { echo "remote_gpu.sh: wheel install failed" >&2; exit 2; }
fi
export PYTHONPATH="$site:$root${PYTHONPATH:+:$PYTHONPATH}"
export PYTHONUNBUFFERED=1

{
  echo "date      $(date -u +%Y-%m-%dT%H:%M:%SZ)"
  echo "command   $*"
  echo "wheels    ${#wheels[@]} from .whl/"
  if command -v nvidia-smi > /dev/null; then
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader \
      | sed 's/^/gpu       /'
  else
    echo "gpu       none (nvidia-smi not found)"
  fi
  "$py" - <<'PY'
import importlib.metadata as md
import platform

print(f"python    {platform.python_version()}")
for name in ("jax", "jaxlib", "mujoco", "mujoco-mjx"):
    try:
        print(f"{name:9s} {md.version(name)}")
    except md.PackageNotFoundError:
        print(f"{name:9s} not installed")
PY
} > "$dest/$name.env.txt" 2>&1

"$@" 2>&1 | tee "$dest/$name.log"
status=${PIPESTATUS[0]}

for path in "${keep[@]}"; do
  if [ -d "$path" ]; then
    tar -C "$(dirname "$path")" "${excludes[@]}" -czf "$dest/$(basename "$path").tgz" \
      "$(basename "$path")"
  elif [ -f "$path" ]; then
    cp "$path" "$dest/"
  else
    echo "remote_gpu.sh: $path was not written" | tee -a "$dest/$name.log" >&2
  fi
done
exit "$status"
