"""inhand runtime: messages, bus, node loop, clock, supervisor, launch files, recorder, CLI."""
