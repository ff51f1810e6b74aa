# The Debian package (docs/WEB.md "The package"): `cpack -G DEB` in a build
# configured with -DCMAKE_INSTALL_PREFIX=/usr (scripts/make_deb.sh makes a
# portable build, -DUMBRA_NATIVE=OFF, and runs cpack) gives
# umbra_VERSION_ARCH.deb with the binaries, the systemd unit template, a
# sysusers.d entry for the service user, the example configuration in
# /etc/umbrad/ and the docs (copyright, changelog.Debian.gz) in
# /usr/share/doc/umbra. Depends come from dpkg-shlibdeps.

# The docs Debian policy asks for: the copyright file and the compressed changelog.
set(UMBRA_DEB_CHANGELOG ${PROJECT_BINARY_DIR}/packaging/changelog.Debian.gz)
file(MAKE_DIRECTORY ${PROJECT_BINARY_DIR}/packaging)
# gzip -n: no name or time stamp, so the file is the same on every build (lintian).
execute_process(COMMAND gzip -9 -n -c ${PROJECT_SOURCE_DIR}/packaging/changelog.Debian
  OUTPUT_FILE ${UMBRA_DEB_CHANGELOG} RESULT_VARIABLE gzip_rc)
if(NOT gzip_rc EQUAL 0)
  message(FATAL_ERROR "gzip packaging/changelog.Debian failed (${gzip_rc})")
endif()
install(FILES packaging/copyright ${UMBRA_DEB_CHANGELOG} DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(FILES docs/WEB.md docs/MONITORING.md docs/SETUP.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
# The service user (the unit's User=umbrad; DynamicUser= takes it when it exists).
install(FILES packaging/umbra.sysusers DESTINATION ${CMAKE_INSTALL_PREFIX}/lib/sysusers.d RENAME umbra.conf)
install(FILES packaging/lintian-overrides DESTINATION ${CMAKE_INSTALL_DATADIR}/lintian/overrides RENAME umbra)

set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME umbra)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_VENDOR "umbra")
# Maintainer: give the real one when building a package to hand out (-DUMBRA_DEB_MAINTAINER=...).
set(UMBRA_DEB_MAINTAINER "umbra maintainers <umbra@example.org>" CACHE STRING "The Debian package's Maintainer")
set(CPACK_PACKAGE_CONTACT "${UMBRA_DEB_MAINTAINER}")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "occluder monitoring from a single camera's shading")
# The extended description; CPack puts the summary above it as the synopsis.
set(CPACK_PACKAGE_DESCRIPTION "umbra estimates the change of the lighting around a known scene from one
camera and reports what blocks or reveals light: umbrad watches cameras
(V4L2, RTSP, MJPEG over HTTP, recordings) and writes events, with MQTT,
Prometheus metrics and a live web view; umbra builds models and replays
recordings.")
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)  # umbra_VERSION_ARCH.deb
set(CPACK_DEBIAN_PACKAGE_RELEASE "")
set(CPACK_DEBIAN_PACKAGE_SECTION video)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "systemd")
set(CPACK_STRIP_FILES ON)
find_program(DPKG dpkg)
if(DPKG)
  execute_process(COMMAND ${DPKG} --print-architecture OUTPUT_VARIABLE arch OUTPUT_STRIP_TRAILING_WHITESPACE)
  set(CPACK_DEBIAN_PACKAGE_ARCHITECTURE ${arch})
endif()
# /etc files are conffiles; postinst creates the user (sysusers) and tells systemd about the unit.
configure_file(packaging/conffiles.in ${PROJECT_BINARY_DIR}/packaging/conffiles @ONLY)
configure_file(packaging/postinst ${PROJECT_BINARY_DIR}/packaging/postinst COPYONLY
  FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
configure_file(packaging/postrm ${PROJECT_BINARY_DIR}/packaging/postrm COPYONLY
  FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
  ${PROJECT_BINARY_DIR}/packaging/conffiles ${PROJECT_BINARY_DIR}/packaging/postinst ${PROJECT_BINARY_DIR}/packaging/postrm)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
# Directories 0755 whatever the umask of the build.
set(CMAKE_INSTALL_DEFAULT_DIRECTORY_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE
  WORLD_READ WORLD_EXECUTE)
include(CPack)
