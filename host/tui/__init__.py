"""The terminal dashboard (`camber dashboard`): a Textual client of the daemon's local API.

It owns no printer state: everything it shows comes from `GET /api/status`, the event WebSocket
and the preview endpoint; closing it never stops a print.
"""
