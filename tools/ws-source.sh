#!/usr/bin/env bash
# Lay out the catkin workspace's source space for this package: WS/src/dandelion is a directory of links to
# each visible top-level entry of the package, never one link to the package itself.
#
# Why: the workspace (.ws) lives inside the package. A single link .ws/src/dandelion -> the package would put
# the workspace inside its own source space, so `find -L` (which rosrun uses) loops through it and finds every
# node several times (nodes/<n>, the devel relay, and both again through the loop), and rosrun then stops to
# ask which one to run. The link farm holds no .ws, so rosrun sees exactly nodes/<n> and its devel relay, and
# picks the relay by itself.
#
# Usage: ws-source.sh PACKAGE_ROOT WORKSPACE   (idempotent; re-run it when a top-level entry is added)
set -euo pipefail
root=$(cd "$1" && pwd)
ws=$2
pkg="$ws/src/dandelion"
mkdir -p "$ws/src"
if [ -L "$pkg" ]; then
  # The older layout (one link): replace it and make catkin configure again, since the env hooks were made
  # for it.
  echo "ws: replacing the link $pkg with a link farm (so rosrun finds each node once)"
  rm -f "$pkg" "$ws/devel/.built"
fi
mkdir -p "$pkg"
for link in "$pkg"/*; do
  [ -L "$link" ] && [ ! -e "$link" ] && rm -f "$link"
done
shopt -s nullglob
for entry in "$root"/*; do
  name=${entry##*/}
  case "$name" in out|node_modules) continue ;; esac
  [ "$(readlink "$pkg/$name" 2>/dev/null)" = "$entry" ] || ln -sfn "$entry" "$pkg/$name"
done
