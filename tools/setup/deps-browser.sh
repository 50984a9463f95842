#!/usr/bin/env bash
# Installs the status page's browser test dependencies when missing: Debian's chromium and chromium-driver, and
# selenium (pinned in tools/requirements-browser.txt) into the project venv. The test runs it itself.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
top=$(cd "$here/../.." && pwd)
venv="${VENV:-$top/.venv}"
missing=()
for p in chromium chromium-driver; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "deps-browser: installing Debian packages: ${missing[*]}"
  sudo_cmd=(); [ "$(id -u)" -eq 0 ] || sudo_cmd=(sudo)
  "${sudo_cmd[@]}" apt-get update -q
  DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
fi
if ! "$venv/bin/python" -c 'import selenium' 2>/dev/null; then
  echo "deps-browser: installing selenium into $venv"
  "$venv/bin/pip" install -q --disable-pip-version-check -r "$top/tools/requirements-browser.txt"
fi
