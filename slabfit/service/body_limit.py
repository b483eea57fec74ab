"""An ASGI middleware that refuses request bodies over a size limit (HTTP 413).

A declared ``Content-Length`` over the limit is refused before a byte is
read. A body without one (chunked) is read into a spooled temporary file
while it is counted, refused as soon as it passes the limit, and otherwise
replayed to the application unchanged. The application never sees more than
``max_bytes``.
"""

from __future__ import annotations

import json
import tempfile

__all__ = ["BodySizeLimit"]

_CHUNK = 1 << 20


class BodySizeLimit:
    def __init__(self, app, max_bytes: int):
        self.app = app
        self.max_bytes = int(max_bytes)

    async def _refuse(self, send, size_text: str) -> None:
        body = json.dumps({"detail": f"the request body is {size_text}; the limit is "
                                     f"{self.max_bytes} bytes ({self.max_bytes / 2**20:.0f} MiB)"}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode()), (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        if declared is not None:
            try:
                length = int(declared)
            except ValueError:
                length = -1
            if length > self.max_bytes:
                return await self._refuse(send, f"{length} bytes")
            if length >= 0:  # a declared length is enforced by the server (h11 checks it)
                return await self.app(scope, self._counting(receive), send)
        spool = tempfile.SpooledTemporaryFile(max_size=8 * _CHUNK)
        size = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                spool.close()
                return None
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_bytes:
                spool.close()
                return await self._refuse(send, f"over {self.max_bytes} bytes")
            spool.write(chunk)
            if not message.get("more_body", False):
                break
        spool.seek(0)
        replayed = False

        async def replay():
            nonlocal replayed
            if replayed:  # the whole body is out: from now on, wait for the client as usual
                return await receive()
            chunk = spool.read(_CHUNK)
            more = spool.tell() < size
            if not more:
                replayed = True
                spool.close()
            return {"type": "http.request", "body": chunk, "more_body": more}

        return await self.app(scope, replay, send)

    def _counting(self, receive):
        """Pass chunks through, but never more than the limit (a lying Content-Length)."""
        seen = 0

        async def counted():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    return {"type": "http.disconnect"}
            return message

        return counted
