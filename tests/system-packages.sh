#!/usr/bin/env bash
# What the test suite needs from the system and pip cannot give: Debian's chromium (the page's
# tests drive it with Playwright by path; no browser is ever downloaded) and PostgreSQL's
# server (the catalog's tests start a throw-away one with its initdb and pg_ctl, as an
# unprivileged user). Installed here when missing: with apt-get as root, or with `sudo -n`;
# without either, it stops at once and says the exact command to run. `make test` runs this
# first.
set -euo pipefail
missing=()
command -v chromium >/dev/null 2>&1 || missing+=(chromium)
{ command -v initdb || ls /usr/lib/postgresql/*/bin/initdb; } >/dev/null 2>&1 \
    || missing+=(postgresql)
[ ${#missing[@]} -eq 0 ] && exit 0
echo "make test: installing Debian packages: ${missing[*]}" >&2
if [ "$(id -u)" = 0 ]; then
    as_root=()
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    as_root=(sudo -n)
else
    echo "make test: the suite needs ${missing[*]}, and this user can install neither as root" \
         "nor with sudo -n. Run:  sudo apt-get install -y ${missing[*]}" >&2
    exit 2
fi
"${as_root[@]}" apt-get update -qq
"${as_root[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
