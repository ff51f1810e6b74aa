# Sourced by scripts/make_deb.sh and, with CI set, scripts/setup.sh: the
# Debian package's compile and link flags. Debian's hardening flags from
# dpkg-buildflags; the optimisation (-O2) stays the project's Release one,
# and -g and the file-prefix map are dropped. -z now as well (lintian
# hardening-no-bindnow): a daemon, resolved at start-up once.
# CI compiles build/ with exactly these (and -DUMBRA_NATIVE=OFF), so that
# make_deb.sh's build-deb/ finds every object in ccache (CCACHE_BASEDIR makes
# the two trees' command lines equal) instead of compiling everything twice.
UMBRA_DEB_CXXFLAGS="$(dpkg-buildflags --get CPPFLAGS) $(dpkg-buildflags --get CXXFLAGS | sed 's/-O[0-9s]//; s/-g //; s/-ffile-prefix-map=[^ ]*//')"
UMBRA_DEB_LDFLAGS="$(dpkg-buildflags --get LDFLAGS) -Wl,-z,now"
