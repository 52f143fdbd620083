"""A loopback emulator of the north finder and the rate table, on real ptys and sockets."""
