"""The project's own network core: wire schemas, keys, transport, clocks, jitter buffer,
priority queue and configuration, shared by both daemons."""
