#!/usr/bin/python3
"""A local RTSP camera for ip_source_test (gst-rtsp-server through
python3-gi): the JPEG files matching PATTERN (a multifilesrc location such
as dir/frame_%05d.jpg), looping at 25 fps, H.264 encoded, at
rtsp://127.0.0.1:PORT/cam.

usage: rtsp_server.py PORT PATTERN"""
import sys

import gi

gi.require_version("Gst", "1.0")
gi.require_version("GstRtspServer", "1.0")
from gi.repository import GLib, Gst, GstRtspServer  # noqa: E402


def main():
    port, pattern = sys.argv[1], sys.argv[2]
    Gst.init(None)
    server = GstRtspServer.RTSPServer()
    server.set_address("127.0.0.1")
    server.set_service(port)
    factory = GstRtspServer.RTSPMediaFactory()
    factory.set_launch(
        "( multifilesrc location=%s loop=true caps=image/jpeg,framerate=25/1 ! jpegdec ! videoconvert"
        " ! x264enc tune=zerolatency speed-preset=ultrafast key-int-max=25 ! rtph264pay name=pay0 pt=96 )" % pattern)
    factory.set_shared(True)
    server.get_mount_points().add_factory("/cam", factory)
    server.attach(None)
    print("serving rtsp://127.0.0.1:%s/cam" % port, flush=True)
    GLib.MainLoop().run()


if __name__ == "__main__":
    main()
