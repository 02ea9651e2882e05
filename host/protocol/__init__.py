"""Sans-I/O firmware protocols: bytes in, events and bytes out. No threads, sleeps or ports."""
