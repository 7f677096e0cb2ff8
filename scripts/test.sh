#!/usr/bin/env bash
# Installs everything the tests need and runs the whole test suite:
# the Rust crates (cargo test, no Python needed) and the Python package
# (built in place with maturin, then pytest). Usage: bash scripts/test.sh
# Set TIGHTPACK_SLOW=1 to include the slow (training) tests.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

# The SR300 tests read pyrealsense2 software-device recordings; the wheel
# needs the system's libusb-1.0 (Debian: libusb-1.0-0). Installed when we can
# (root with apt), otherwise those tests skip with the reason.
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    (apt-get install -y -q libusb-1.0-0 >/dev/null 2>&1 || \
      (apt-get update -q >/dev/null 2>&1 && apt-get install -y -q libusb-1.0-0 >/dev/null 2>&1)) || \
      echo "note: could not install libusb-1.0-0; the SR300 recording tests will skip"
  fi
fi

# A project-local virtual environment: nothing outside the checkout changes.
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
# shellcheck disable=SC1091
. .venv/bin/activate
python -m pip install -q --upgrade pip
python -m pip install -q "maturin>=1.9,<2"

mkdir -p "$root/target"
echo "== cargo test (Rust core: env, scripted, hardware)"
cargo test --workspace --exclude tightpack-py 2>&1 | tee "$root/target/cargo-test.log" | grep -E "^(test result|running|error|failures|---- )|panicked|FAILED" || true
if grep -qE "^test result: FAILED|^error(\[|:)" "$root/target/cargo-test.log"; then
  echo "cargo test failed (full log: target/cargo-test.log)"; exit 1
fi

echo "== build the Python package in place (dev profile, shares cargo's artifacts)"
maturin develop -q --extras test,train,hardware,ray

echo "== pytest"
markers="not slow"
[ "${TIGHTPACK_SLOW:-0}" = "1" ] && markers=""
python -m pytest -q --durations=25 -m "$markers" tests
