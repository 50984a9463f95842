#!/usr/bin/env bash
# Installs the status page's browser test dependencies when missing: Debian's chromium and chromium-driver, and
# selenium (pinned in tools/requirements-browser.txt) into the project venv. The test runs it itself.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
top=$(cd "$here/../.." && pwd)
venv="${VENV:-$top/.venv}"
. "$here/apt-missing.sh"
apt_install_missing deps-browser chromium chromium-driver
if ! "$venv/bin/python" -c 'import selenium' 2>/dev/null; then
  echo "deps-browser: installing selenium into $venv"
  "$venv/bin/pip" install -q --disable-pip-version-check -r "$top/tools/requirements-browser.txt"
fi
