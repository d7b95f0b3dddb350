#!/usr/bin/env bash
# The one step that installs system packages (Debian/Ubuntu): Chromium for the report's
# browser test, PostgreSQL for the scale-out test, and the unprivileged user PostgreSQL
# runs as when the tests run as root. `make system-deps` runs it; `.ci/run` calls that.
# Tests never install anything: without these packages they skip with one reason line.
set -euo pipefail
PACKAGES=(chromium postgresql)
PG_USER=lander_pg

missing=()
command -v chromium >/dev/null 2>&1 || missing+=(chromium)
compgen -G "/usr/lib/postgresql/*/bin/initdb" >/dev/null || missing+=(postgresql)

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then
    SUDO="sudo"
  elif [ "${#missing[@]}" -gt 0 ]; then
    echo "system-deps: missing ${missing[*]}; install them as root:" >&2
    echo "  apt-get install -y ${PACKAGES[*]}" >&2
    exit 1
  fi
fi

if [ "${#missing[@]}" -gt 0 ]; then
  echo "system-deps: installing ${missing[*]}"
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q "${missing[@]}"
fi

# PostgreSQL refuses to run as root: the scale-out test runs it as this user.
if [ "$(id -u)" -eq 0 ] && ! id "$PG_USER" >/dev/null 2>&1; then
  useradd --system --no-create-home "$PG_USER"
fi
echo "system-deps: chromium $(command -v chromium), postgresql $(compgen -G '/usr/lib/postgresql/*/bin' | tail -1)"
