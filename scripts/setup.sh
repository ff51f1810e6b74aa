#!/usr/bin/env bash
# One-time (and idempotent) set-up on Debian 12 as root: installs the Debian
# packages that are missing, fetches the npm asset packages into .cache/npm,
# builds umbra in build/ and converts the assets into assets/. Every step is
# skipped when its result is already there, so a second run takes seconds.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
say() { printf '\033[1m[setup]\033[0m %s\n' "$*" >&2; }

PACKAGES=(cmake ninja-build g++ pkg-config ccache
  libembree-dev libeigen3-dev libopencv-dev libpng-dev libjpeg62-turbo-dev libopenexr-dev libspdlog-dev libyaml-cpp-dev libcli11-dev
  libgtest-dev libgmock-dev libbenchmark-dev libtbb-dev libsystemd-dev python3-numpy python3-scipy
  systemd  # systemd-analyze verifies the installed unit (tests/daemon/systemd_unit_test.cc)
  # umbrad's monitoring (docs/MONITORING.md): MQTT client library, the broker and
  # mosquitto_sub that mqtt_test runs, the /metrics HTTP server, promtool for metrics_test
  mosquitto mosquitto-clients libmosquitto-dev libcpp-httplib-dev prometheus
  clang-14 libfuzzer-14-dev libclang-rt-14-dev  # the fuzz build (scripts/fuzz.sh)
  # the web view and IP cameras (docs/WEB.md): web_test's browser, ip_source_test's RTSP server, the package's lintian
  chromium chromium-driver python3-selenium gstreamer1.0-rtsp gir1.2-gst-rtsp-server-1.0 python3-gi gstreamer1.0-plugins-good gstreamer1.0-plugins-ugly lintian dpkg-dev)
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# Node's npm may come from another package than Debian's `npm` (e.g. a bundled nodejs): take any npm.
command -v npm >/dev/null 2>&1 || missing+=(nodejs npm)
if ((${#missing[@]})); then
  say "installing Debian packages: ${missing[*]}"
  if [[ $(id -u) -ne 0 ]]; then echo "[setup] run as root to install packages" >&2; exit 1; fi
  apt-get update -q
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}"
else
  say "Debian packages: all present"
fi

# Assets: the Stanford bunny and the CC0 HDRIs, as npm packages (pinned).
NPM_DIR="$ROOT/.cache/npm"
if [[ -f "$NPM_DIR/node_modules/bunny/index.js" && -d "$NPM_DIR/node_modules/@pmndrs/assets/hdri" ]]; then
  say "npm assets: present in .cache/npm"
else
  say "fetching npm packages bunny@1.0.1 and @pmndrs/assets@1.7.0 into .cache/npm"
  mkdir -p "$NPM_DIR"
  npm install --prefix "$NPM_DIR" --no-audit --no-fund --no-package-lock --no-save \
    bunny@1.0.1 @pmndrs/assets@1.7.0 >&2
fi

say "building (Release) in build/"
CMAKE_ARGS=(-G Ninja -DCMAKE_BUILD_TYPE=Release)
# CI (CI set in the environment) builds with -Werror: a new warning fails the run.
# Otherwise the build keeps what it had (off for a new build), so that a local
# run after a CI-style one does not change the flags and rebuild everything.
# CI also compiles build/ portable with the Debian package's hardening flags
# (scripts/deb_flags.sh): the suite then tests the objects the package ships,
# and scripts/make_deb.sh finds all of them in ccache instead of compiling the
# libraries, umbra and umbrad a second time (6-7 min on two cores, cold).
# Like -Werror, a later run without CI keeps these flags in build/'s cache:
# remove build/ to compile it for this machine's CPU again.
if [[ -n "${CI:-}" ]]; then
  source "$ROOT/scripts/deb_flags.sh"
  CMAKE_ARGS+=(-DUMBRA_WERROR=ON -DUMBRA_NATIVE=OFF "-DCMAKE_CXX_FLAGS=$UMBRA_DEB_CXXFLAGS"
    "-DCMAKE_EXE_LINKER_FLAGS=$UMBRA_DEB_LDFLAGS")
fi
# ccache, when installed, makes rebuilds after a checkout cheap; the build does not need it.
# CCACHE_BASEDIR: paths in the hash relative to the checkout, so other trees of it share objects.
if command -v ccache >/dev/null 2>&1; then
  CMAKE_ARGS+=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
  export CCACHE_BASEDIR="$ROOT"
fi
cmake -S "$ROOT" -B "$ROOT/build" "${CMAKE_ARGS[@]}" >/dev/null
cmake --build "$ROOT/build" -j"$(nproc)"

# umbra, umbrad, the systemd unit template and the example configuration
# into /usr/local (systemd/README.md). Needs root; a user build skips it.
if [[ $(id -u) -eq 0 ]]; then
  say "installing umbra and umbrad into /usr/local (cmake --install build)"
  cmake --install "$ROOT/build" >/dev/null
else
  say "not root: skipping cmake --install (the systemd unit test will skip)"
fi

say "converting assets into assets/ (bunny.ply, hdri/*.exr)"
"$ROOT/build/cli/umbra" assets --npm-dir "$NPM_DIR" --out "$ROOT/assets" --bunny-height 0.2 >&2
