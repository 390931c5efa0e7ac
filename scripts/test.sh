#!/usr/bin/env bash
# Install dynsurf with its test dependencies into ./.venv and run the whole test suite.
# This is the README's test command and exactly what CI (.ci/run) runs.
# `--fast` (first argument): the same static checks, then only the fast tier of tests
# (pytest -m "not slow", the inner loop); other arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
tier=()
if [ "${1:-}" = "--fast" ]; then
  shift
  tier=(-m "not slow")
fi

# The viewer test drives Debian's Chromium headless (Playwright never downloads a browser).
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  else
    echo "chromium is missing: install Debian's 'chromium' package (sudo apt-get install chromium)" >&2
    exit 1
  fi
fi

# The glTF export tests: Blender imports the GLB (Debian's blender), the Khronos validator
# checks it (npm gltf-validator, pinned, into the ignored .tools/node).
missing=""
command -v blender >/dev/null 2>&1 || missing="blender"
command -v npm >/dev/null 2>&1 || missing="$missing nodejs npm"
if [ -n "$missing" ] && [ "$(id -u)" = 0 ]; then
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
fi
if [ ! -d .tools/node/node_modules/gltf-validator ] && command -v npm >/dev/null 2>&1; then
  npm install --silent --prefix .tools/node gltf-validator@2.0.0-dev.3.10 >/dev/null
fi
# The web page's JavaScript lint + format check (eslint.config.mjs, docs/web.md "Lint"): eslint
# and @stylistic's rules, pinned, into the same .tools/node (reinstalled when the pins change).
ESLINT_PINS="eslint@9.39.5 @eslint/js@9.39.5 @stylistic/eslint-plugin@4.4.1"
if [ "$(cat .tools/node/eslint-pins 2>/dev/null)" != "$ESLINT_PINS" ] && command -v npm >/dev/null 2>&1; then
  npm install --silent --save-exact --prefix .tools/node $ESLINT_PINS >/dev/null
  echo "$ESLINT_PINS" > .tools/node/eslint-pins
fi

[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[sample,dev,cluster]'

# The static checks, before any test: lint, types (mypy's config in pyproject.toml checks
# src/dynsurf), the architecture's import contracts ([tool.importlinter] in pyproject.toml),
# the web page's JavaScript (eslint: lint + format, never vendor/).
# Each failure ends the run with one line naming the check; both caches live in ignored dirs.
check() {
  local name="$1"; shift
  if ! "$@"; then
    echo "scripts/test.sh: the $name check failed (run: ${*#.venv/bin/})" >&2
    exit 1
  fi
}
check ruff .venv/bin/ruff check src tests benchmarks
check mypy .venv/bin/mypy --cache-dir .mypy_cache
check import-linter .venv/bin/lint-imports --no-logo --cache-dir .import_linter_cache
check eslint .tools/node/node_modules/.bin/eslint --config eslint.config.mjs src/dynsurf/deploy/web/js

set +e
# the 25 slowest tests close the output: where the next cut of the suite's time should go
.venv/bin/python -m pytest -q --durations=25 ${tier[@]+"${tier[@]}"} "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: failing" >&2
  exit 1
fi
exit "$rc"
