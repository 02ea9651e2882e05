"""The only code that touches a port: pyserial devices and URLs (socket://, rfc2217://)."""
