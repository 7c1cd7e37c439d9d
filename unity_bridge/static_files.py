"""The browser lab's files, served on the bridge's own port to HTTP GETs that are not websocket upgrades.

Pure lookup, no I/O beyond reading the files: ``StaticFiles.response(path)`` -> (status, content type,
body). What is served, and nothing else:
- ``/`` and the page's own files from ``unity_bridge/web/`` (index.html, *.js, *.css, *.png);
- ``/vendor/<npm package>/<file>`` from ``unity_bridge/web/node_modules/`` (three, roslib and roslib's
  dependencies, installed by ``make setup`` from the committed package-lock.json), only for the packages
  named in ``VENDOR`` and only files with a known type.
A path with ``..``, a backslash, a NUL, a hidden component, or one that resolves (symlinks included) outside
its root is refused with 404, the same answer as a file that is not there: nothing tells a prober which.
The page itself holds no secret: the bridge's token and allow-lists are enforced on the websocket, so the
page can do exactly what any other client with the same token can (docs/browser.md)."""
import http
import os
import urllib.parse

WEB_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "web")

TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
         ".mjs": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8",
         ".json": "application/json", ".png": "image/png", ".svg": "image/svg+xml",
         ".ico": "image/x-icon"}

# npm packages the page may load (roslib 2.1.0's runtime dependencies included).
VENDOR = frozenset(("three", "roslib", "eventemitter3", "uuid", "bson", "cbor2", "fast-png", "iobuffer",
                    "fflate", "@cto.af"))


class StaticFiles:
    def __init__(self, root=WEB_DIR):
        self.root = os.path.realpath(root)
        self.vendor = os.path.join(self.root, "node_modules")
        self._cache = {}  # path -> (mtime_ns, size, bytes): answered on the event loop, so read once

    def resolve(self, url_path):
        """The file for a request path (query and fragment ignored), or None when it must not be served."""
        path = urllib.parse.unquote(urllib.parse.urlsplit(url_path).path)
        if "\\" in path or "\0" in path or not path.startswith("/"):
            return None
        parts = [p for p in path.split("/") if p]
        if any(p in (".", "..") or p.startswith(".") for p in parts):
            return None
        if not parts:
            parts = ["index.html"]
        if parts[0] == "vendor":
            if len(parts) < 3 or parts[1] not in VENDOR:
                return None
            root, rel = self.vendor, parts[1:]
        else:
            if parts[0] == "node_modules":
                return None
            root, rel = self.root, parts
        if os.path.splitext(rel[-1])[1] not in TYPES:
            return None
        full = os.path.realpath(os.path.join(root, *rel))
        if not full.startswith(os.path.realpath(root) + os.sep) or not os.path.isfile(full):
            return None
        return full

    def response(self, url_path):
        """(HTTPStatus, content type, body bytes) for a GET of ``url_path``."""
        full = self.resolve(url_path)
        if full is None:
            return http.HTTPStatus.NOT_FOUND, "text/plain; charset=utf-8", b"unity_bridge: not found\n"
        try:
            st = os.stat(full)
            hit = self._cache.get(full)
            if hit is not None and hit[:2] == (st.st_mtime_ns, st.st_size):
                body = hit[2]
            else:
                with open(full, "rb") as f:
                    body = f.read()
                self._cache[full] = (st.st_mtime_ns, st.st_size, body)
        except OSError:
            return http.HTTPStatus.NOT_FOUND, "text/plain; charset=utf-8", b"unity_bridge: not found\n"
        return http.HTTPStatus.OK, TYPES[os.path.splitext(full)[1]], body
