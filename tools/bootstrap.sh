#!/usr/bin/env bash
# Standalone set-up on a machine with no apt ROS: a virtual environment with
# the pinned ROS 2 Jazzy wheels (requirements/jazzy.lock), then a real colcon
# build of this package into install/.  Idempotent: a second run reinstalls
# nothing unless the lock changed, and rebuilds the package (a few seconds).
#
# On a robot with apt Jazzy this script is not used: see README "On a robot".
#
# Environment:
#   FF_VENV    where the venv lives (default: <repo>/.venv)
#   PYTHON     the interpreter to build the venv from (default: python3)
set -eo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
venv=${FF_VENV:-$repo/.venv}
python=${PYTHON:-python3}
lock=$repo/requirements/jazzy.lock

if [ -n "${ROS_DISTRO:-}" ] && [ "${FF_ALLOW_WHEELS_OVER_APT:-0}" != 1 ]; then
  echo "bootstrap: ROS_DISTRO=$ROS_DISTRO is already sourced; this script is for" >&2
  echo "machines without apt ROS.  Use colcon build in a workspace instead (README)." >&2
  echo "Set FF_ALLOW_WHEELS_OVER_APT=1 to override." >&2
  exit 2
fi

stamp=$venv/.ff_snap_ros_lock.sha256
want=$(sha256sum "$lock" | cut -d' ' -f1)
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  if [ -L "$venv" ]; then
    # venv --clear would empty the link's target, another tree's venv.
    echo "bootstrap: $venv is a symlink to a venv built from another lock;" >&2
    echo "refusing to rebuild it.  Remove the link, or set FF_VENV." >&2
    exit 2
  fi
  echo "bootstrap: creating $venv from $lock" >&2
  "$python" -m venv --clear "$venv"
  "$venv/bin/python" -m pip install --quiet --no-deps --require-hashes \
    -r "$lock" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
  "$venv/bin/python" -m pip check
  echo "$want" > "$stamp"
fi

# Build the package exactly as on a robot: colcon, ament_python, install/.
cd "$repo"
# shellcheck disable=SC1091
. "$venv/bin/activate"
colcon --log-base "$repo/_ws/log" build --paths "$repo" \
  --build-base "$repo/_ws/build" --install-base "$repo/_ws/install" \
  --event-handlers console_cohesion- summary- status- terminal_title- >/dev/null
test -x "$repo/_ws/install/ff_snap_ros/lib/ff_snap_ros/demo"
echo "bootstrap: install tree ready at $repo/_ws/install" >&2
