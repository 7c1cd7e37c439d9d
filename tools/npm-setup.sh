#!/usr/bin/env bash
# npm packages, exactly as locked in each directory's package-lock.json:
# - tests/bridge: the bridge tests' clients (roslibjs 2.1.0 and playwright-core; no browser download);
# - unity_bridge/web: the browser lab page's scripts (three, roslib), served by unity_bridge itself.
# Idempotent: `npm ci` runs in a directory only when its lock file changed since its last install.
# Node itself: whatever is installed, else Debian's nodejs and npm.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then
  echo "npm-setup: node/npm missing; installing Debian's nodejs and npm"
  sudo=""; [ "$(id -u)" = 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends nodejs npm
fi
for rel in tests/bridge unity_bridge/web; do
  dir="$here/$rel"
  stamp="$dir/node_modules/.npm-ci-stamp"
  if [ -f "$stamp" ] && cmp -s "$stamp" "$dir/package-lock.json"; then
    continue
  fi
  echo "npm-setup: npm ci in $rel"
  (cd "$dir" && PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --no-audit --no-fund --loglevel=error)
  cp "$dir/package-lock.json" "$stamp"
done
