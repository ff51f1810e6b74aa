#!/usr/bin/env bash
# The Debian package built by scripts/make_deb.sh: its file list has the
# binaries, the unit template, the sysusers entry, the example configuration
# and the docs; its control data has Depends (from dpkg-shlibdeps) and the
# conffile; the unit points at /usr/bin/umbrad and /etc/umbrad; the packaged
# umbrad runs; lintian finds no error or warning beyond the overrides the
# package ships, each with its reason, and no stale override; and
# `systemd-analyze verify` passes on the unit as installed, in a scratch root
# holding the package's files and the systemd units it runs among (no dpkg -i
# on this machine). Label `package`: scripts/test.sh runs it after
# scripts/make_deb.sh when CI is set.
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
for f in ./usr/bin/umbra ./usr/bin/umbrad ./usr/libexec/umbra/umbrad-main ./usr/lib/systemd/system/umbrad@.service ./usr/lib/sysusers.d/umbra.conf \
         ./etc/umbrad/umbrad.example.yaml ./usr/share/doc/umbra/copyright ./usr/share/doc/umbra/changelog.Debian.gz \
         ./usr/share/doc/umbra/WEB.md ./usr/share/lintian/overrides/umbra; do
  check "lists $f" "grep -qE ' ${f//./\\.}\$' <<<\"\$contents\""
done
check "umbrad-main is not in PATH" "! grep -qE ' \./usr/s?bin/umbrad-main\$' <<<\"\$contents\""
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

# systemd-analyze verify --root: the unit as installed, its ExecStart= binary
# the packaged one. The scratch root is the package's files plus what the unit
# refers to outside it: the host's targets and slices (the package depends on
# systemd) and /usr/bin/kill (ExecReload=). An instance, since a template
# cannot be verified; any message about it fails the check.
mkdir -p "$tmp/root/usr/bin"
ln -sfn usr/bin "$tmp/root/bin"
cp /usr/bin/kill "$tmp/root/usr/bin/kill"
cp /usr/lib/systemd/system/*.target /usr/lib/systemd/system/*.slice "$tmp/root/usr/lib/systemd/system/"
verify_rc=0
verify="$(systemd-analyze verify --root="$tmp/root" umbrad@demo.service 2>&1)" || verify_rc=$?
check "systemd-analyze verify on the installed unit" "[[ $verify_rc -eq 0 && -z \"\$verify\" ]]"
[[ -z "$verify" ]] || printf '%s\n' "$verify" >&2

# lintian, with the overrides the package ships (usr/share/lintian/overrides/umbra).
overrides="$tmp/root/usr/share/lintian/overrides/umbra"
# Each override needs its reason: a comment line above its block of override lines.
check "every lintian override has a reason above it" \
  "awk '/^#/ {c = 1; next} /^[[:space:]]*\$/ {c = 0; next} !c {print \"no reason: \" \$0 > \"/dev/stderr\"; bad = 1} END {exit bad}' \"$overrides\""
if command -v lintian >/dev/null 2>&1; then
  lint_rc=0
  # -I: informational tags too, among them unused-override (an override nothing needs any more).
  lint="$(lintian -I --fail-on error,warning "$deb" 2>&1)" || lint_rc=$?
  check "lintian: no error or warning beyond the overrides (exit $lint_rc)" "[[ $lint_rc -eq 0 ]] && ! grep -qE '^[EW]: ' <<<\"\$lint\""
  check "lintian: no stale override" "! grep -qE 'unused-override|mismatched-override' <<<\"\$lint\""
  printf '%s\n' "$lint" | grep -E '^[EWI]: ' >&2 || true
elif [[ -n "${CI:-}" ]]; then
  check "lintian is installed (CI; scripts/setup.sh installs it)" false
else
  echo "skipped: lintian checks (lintian is not installed; scripts/setup.sh installs it)"
fi
exit $fail
