#!/usr/bin/env bash
# The Debian package built by scripts/make_deb.sh: its file list has the
# binaries, the unit template, the sysusers entry, the example configuration
# and the docs; its control data has Depends (from dpkg-shlibdeps) and the
# conffile; the unit points at /usr/bin/umbrad and /etc/umbrad; the packaged
# umbrad runs. Label `package`: scripts/test.sh leaves it out (the portable
# build takes long); run scripts/make_deb.sh, then ctest -L package.
#   deb_test.sh DEB_OR_BUILD_DIR
set -euo pipefail
target="${UMBRA_DEB:-${1:?usage: deb_test.sh DEB_OR_BUILD_DIR}}"
if [[ -d "$target" ]]; then
  deb="$(ls -t "$target"/umbra_*.deb 2>/dev/null | head -1 || true)"
else
  deb="$target"
fi
if [[ -z "$deb" || ! -f "$deb" ]]; then
  echo "FAIL: no umbra_*.deb at '$target': run scripts/make_deb.sh first" >&2
  exit 1
fi
echo "checking $deb"
fail=0
check() { if ! eval "$2"; then echo "FAIL: $1" >&2; fail=1; else echo "ok: $1"; fi; }
contents="$(dpkg-deb -c "$deb")"
info="$(dpkg-deb -I "$deb")"
for f in ./usr/bin/umbra ./usr/bin/umbrad ./usr/lib/systemd/system/umbrad@.service ./usr/lib/sysusers.d/umbra.conf \
         ./etc/umbrad/umbrad.example.yaml ./usr/share/doc/umbra/copyright ./usr/share/doc/umbra/changelog.Debian.gz \
         ./usr/share/doc/umbra/WEB.md ./usr/share/lintian/overrides/umbra; do
  check "lists $f" "grep -qE ' ${f//./\\.}\$' <<<\"\$contents\""
done
check "Package: umbra" "grep -qE '^ Package: umbra$' <<<\"\$info\""
check "Depends from shlibdeps (libc6, libopencv)" "grep -E '^ Depends:' <<<\"\$info\" | grep -q libc6 && grep -E '^ Depends:' <<<\"\$info\" | grep -q libopencv"
check "Architecture is dpkg's" "grep -qE '^ Architecture: $(dpkg --print-architecture)$' <<<\"\$info\""
check "file name umbra_VERSION_ARCH.deb" "[[ \$(basename \"\$deb\") =~ ^umbra_[0-9.]+_$(dpkg --print-architecture)\\.deb$ ]]"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
dpkg-deb -x "$deb" "$tmp/root"
dpkg-deb -e "$deb" "$tmp/control"
check "conffiles has the example configuration" "grep -qx /etc/umbrad/umbrad.example.yaml \"$tmp/control/conffiles\""
check "postinst creates the user" "grep -q systemd-sysusers \"$tmp/control/postinst\""
unit="$tmp/root/usr/lib/systemd/system/umbrad@.service"
check "unit runs /usr/bin/umbrad with /etc/umbrad/%i.yaml" "grep -qx 'ExecStart=/usr/bin/umbrad --config /etc/umbrad/%i.yaml' \"$unit\""
check "unit user is the sysusers one" "grep -qx 'User=umbrad' \"$unit\" && grep -q '^u umbrad ' \"$tmp/root/usr/lib/sysusers.d/umbra.conf\""
check "changelog.Debian.gz is gzip" "gzip -t \"$tmp/root/usr/share/doc/umbra/changelog.Debian.gz\""
check "the packaged umbrad runs" "\"$tmp/root/usr/bin/umbrad\" --help >/dev/null"
exit $fail
