#!/usr/bin/env bash
# Builds the Debian package umbra_VERSION_ARCH.deb (cmake/packaging.cmake):
# a portable build (-DUMBRA_NATIVE=OFF, Debian's hardening flags from
# dpkg-buildflags, no tests or benchmarks) in its own build directory, then
# cpack -G DEB and lintian on the result (UMBRA_DEB_LINTIAN=0: not here; the
# package test, tests/packaging/deb_test.sh, runs it and fails on what it finds).
#   scripts/make_deb.sh [BUILD_DIR]   (default build-deb; the .deb is left there)
#
# It costs a full release build of the libraries, umbra and umbrad (no tests,
# no benchmarks), unless ccache holds the objects: a local build/ is compiled
# for this machine's CPU (-march=native) without the hardening flags and shares
# nothing, but CI's build/ is compiled with this script's flags
# (scripts/setup.sh), so there the package build is all ccache hits.
# Measured (docs/WEB.md, "The Debian package"): cold 13 min of CPU, 6-7 min
# on two idle cores; warm 14 s.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="${1:-$ROOT/build-deb}"
say() { printf '\033[1m[make_deb]\033[0m %s\n' "$*" >&2; }
# Hardening: Debian's flags (scripts/deb_flags.sh, shared with the CI build of build/).
source "$ROOT/scripts/deb_flags.sh"
launcher=()
command -v ccache >/dev/null 2>&1 && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
# Relative paths in ccache's hash: an object of build/ compiled with the same flags is a hit here.
export CCACHE_BASEDIR="$ROOT"
# CI: -Werror as in build/ (scripts/setup.sh), which also keeps the two trees' command lines equal.
werror=OFF
if [[ -n "${CI:-}" ]]; then werror=ON; fi
say "configuring $BUILD (portable, prefix /usr)"
cmake -S "$ROOT" -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release -DUMBRA_NATIVE=OFF \
  -DUMBRA_BUILD_TESTS=OFF -DUMBRA_BUILD_BENCHMARKS=OFF -DCMAKE_INSTALL_PREFIX=/usr \
  -DUMBRA_WERROR=$werror \
  -DCMAKE_CXX_FLAGS="$UMBRA_DEB_CXXFLAGS" -DCMAKE_EXE_LINKER_FLAGS="$UMBRA_DEB_LDFLAGS" "${launcher[@]}"
say "building umbra and umbrad"
cmake --build "$BUILD" -j"${JOBS:-2}"
say "packaging"
(cd "$BUILD" && cpack -G DEB)
deb="$(ls -t "$BUILD"/umbra_*.deb | head -1)"
say "built $deb"
if [[ "${UMBRA_DEB_LINTIAN:-1}" != 0 ]] && command -v lintian >/dev/null 2>&1; then
  say "lintian (overrides: packaging/lintian-overrides)"
  lintian --info "$deb" || say "lintian reported problems (see above)"
fi
echo "$deb"
