"""The authority portal: server-rendered pages under /portal (``app.portal.routes``)."""
