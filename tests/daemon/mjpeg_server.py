#!/usr/bin/python3
"""A local MJPEG-over-HTTP camera for ip_source_test: serves the JPEG files of
a directory, in name order and looping, as multipart/x-mixed-replace at FPS
frames per second on 127.0.0.1:PORT, any path. With USER:PASSWORD every
request needs that HTTP basic auth (401 otherwise).

usage: mjpeg_server.py PORT DIR FPS [USER:PASSWORD]"""
import base64
import http.server
import os
import sys
import time


def main():
    port, folder, fps = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
    credentials = sys.argv[4] if len(sys.argv) > 4 else ""
    frames = [open(os.path.join(folder, n), "rb").read() for n in sorted(os.listdir(folder)) if n.endswith(".jpg")]
    expected = "Basic " + base64.b64encode(credentials.encode()).decode() if credentials else ""

    class Handler(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args):
            pass

        def do_GET(self):
            if expected and self.headers.get("Authorization", "") != expected:
                self.send_response(401)
                self.send_header("WWW-Authenticate", 'Basic realm="camera"')
                self.end_headers()
                return
            self.send_response(200)
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
            self.end_headers()
            i = 0
            try:
                while True:
                    jpeg = frames[i % len(frames)]
                    self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n" % len(jpeg))
                    self.wfile.write(jpeg + b"\r\n")
                    self.wfile.flush()
                    i += 1
                    time.sleep(1 / fps)
            except (BrokenPipeError, ConnectionResetError):
                pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", port), Handler)
    server.daemon_threads = True
    print("serving %d frames on %d" % (len(frames), port), flush=True)
    server.serve_forever()


if __name__ == "__main__":
    main()
