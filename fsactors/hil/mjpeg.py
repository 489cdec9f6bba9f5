"""An MJPEG-over-HTTP stream on 127.0.0.1 (``multipart/x-mixed-replace``, what IP cameras send
and what ``cv2.VideoCapture("http://...")`` reads): each client gets every frame published
after it connected; a slow client skips frames rather than delaying the others."""

from __future__ import annotations

import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

BOUNDARY = "fsactorsframe"
PATH = "/stream.mjpg"


class MjpegServer:
    """Serves the latest JPEG at ``http://127.0.0.1:<port>/stream.mjpg`` (``port`` 0: any free
    one; :attr:`url` says which)."""

    def __init__(self, port: int = 0, host: str = "127.0.0.1"):
        self._cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._seq = 0
        self._closed = False
        self.clients = 0
        self.frames_sent = 0
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:  # no access log on stderr
                pass

            def do_GET(self) -> None:
                if self.path != PATH:
                    self.send_error(404, f"the stream is at {PATH}")
                    return
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                server._stream(self)

        self._http = ThreadingHTTPServer((host, port), Handler)
        self._http.daemon_threads = True
        self.url = f"http://{host}:{self._http.server_address[1]}{PATH}"
        self._thread = threading.Thread(target=self._http.serve_forever, name="mjpeg-http",
                                        daemon=True)

    def start(self) -> MjpegServer:
        self._thread.start()
        return self

    def publish(self, jpeg: bytes) -> None:
        """The next frame (a JPEG file's bytes) for every client."""
        with self._cond:
            self._jpeg, self._seq = jpeg, self._seq + 1
            self._cond.notify_all()

    def _stream(self, handler: BaseHTTPRequestHandler) -> None:
        seen = self._seq
        with self._cond:
            self.clients += 1
        try:
            while True:
                with self._cond:
                    self._cond.wait_for(lambda: self._seq != seen or self._closed, timeout=1.0)
                    if self._closed:
                        return
                    if self._seq == seen:
                        continue
                    jpeg, seen = self._jpeg, self._seq
                head = (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                        f"Content-Length: {len(jpeg)}\r\n\r\n").encode()
                handler.wfile.write(head + jpeg + b"\r\n")
                handler.wfile.flush()
                self.frames_sent += 1
        except (BrokenPipeError, ConnectionResetError, OSError):
            return  # the client went
        finally:
            with self._cond:
                self.clients -= 1

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._http.shutdown()
        self._http.server_close()
        self._thread.join(timeout=2.0)
