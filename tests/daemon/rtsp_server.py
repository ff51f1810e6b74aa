#!/usr/bin/python3
"""A local RTSP camera for ip_source_test (gst-rtsp-server through
python3-gi): the image files matching PATTERN (a multifilesrc location such
as dir/frame_%05d.jpg; JPEG or PNG by the extension) at 25 fps, H.264, at
rtsp://127.0.0.1:PORT/cam.

  default     the files loop; H.264 at x264's default quality (lossy, as a
              camera sends it) over the transport the client asks for.
  --lossless  H.264 at quantiser 0 (x264's lossless mode, High 4:4:4
              Predictive) of full-range Y444 whose luma is the 8-bit grey
              value itself, so a grey frame decodes to the same pixels; TCP
              only (interleaved in the RTSP connection), so no datagram can
              be lost on a busy machine. Each client gets its own stream
              from the first file.
  --once      the files are sent once; at the end of the stream the mount is
              removed (a reconnecting client gets 404, as if the camera were
              gone) and "end of stream after N frames" is printed.

usage: rtsp_server.py PORT PATTERN [--lossless] [--once]"""
import argparse

import gi

gi.require_version("Gst", "1.0")
gi.require_version("GstRtsp", "1.0")
gi.require_version("GstRtspServer", "1.0")
from gi.repository import GLib, Gst, GstRtsp, GstRtspServer  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description="local RTSP camera for ip_source_test")
    parser.add_argument("port")
    parser.add_argument("pattern")
    parser.add_argument("--lossless", action="store_true")
    parser.add_argument("--once", action="store_true")
    args = parser.parse_args()
    Gst.init(None)
    server = GstRtspServer.RTSPServer()
    server.set_address("127.0.0.1")
    server.set_service(args.port)
    png = args.pattern.lower().endswith(".png")
    source = "multifilesrc name=src location=%s loop=%s caps=image/%s,framerate=25/1 ! %s" % (
        args.pattern, "false" if args.once else "true", "png" if png else "jpeg", "pngdec" if png else "jpegdec")
    # Paced at the frame rate, as a camera sends (a file source alone would go as fast as it can).
    source += " ! identity sync=true"
    if args.lossless:
        # colorimetry 1:4:0:0 = full range (0-255), BT.601: grey v becomes Y = v, U = V = 128, and x264
        # flags the range in the stream, so the decoder's YUV -> BGR gives back v in every channel. The
        # profile is fixed: left open, the negotiation once chose baseline, which has no lossless mode
        # (x264 then fails rather than send a lossy stream); High 4:4:4 takes Y444, not I420.
        encode = ("videoconvert ! video/x-raw,format=Y444,colorimetry=1:4:0:0 ! x264enc pass=quant quantizer=0"
                  " qp-min=0 tune=zerolatency speed-preset=ultrafast key-int-max=25 ! video/x-h264,profile=high-4:4:4")
    else:
        encode = "videoconvert ! x264enc tune=zerolatency speed-preset=ultrafast key-int-max=25"
    factory = GstRtspServer.RTSPMediaFactory()
    factory.set_launch("( %s ! %s ! rtph264pay name=pay0 pt=96 )" % (source, encode))
    mounts = server.get_mount_points()
    if args.lossless:
        factory.set_protocols(GstRtsp.RTSPLowerTrans.TCP)
        factory.set_shared(False)
    else:
        factory.set_shared(True)
    if args.once:
        # Count what reaches the payloader; at its EOS (the last file sent) take the mount away.
        frames = [0]

        def ended():
            mounts.remove_factory("/cam")
            print("end of stream after %d frames" % frames[0], flush=True)
            return False

        def probe(pad, info):
            if info.type & Gst.PadProbeType.BUFFER:
                frames[0] += 1
            elif info.get_event().type == Gst.EventType.EOS:
                GLib.idle_add(ended)
            return Gst.PadProbeReturn.OK

        def configure(factory, media):
            pad = media.get_element().get_by_name("pay0").get_static_pad("sink")
            pad.add_probe(Gst.PadProbeType.BUFFER | Gst.PadProbeType.EVENT_DOWNSTREAM, probe)

        factory.connect("media-configure", configure)
    mounts.add_factory("/cam", factory)
    server.attach(None)
    print("serving rtsp://127.0.0.1:%s/cam" % args.port, flush=True)
    GLib.MainLoop().run()


if __name__ == "__main__":
    main()
