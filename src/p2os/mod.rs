//! The Pioneer P2OS robot link: packet codec, SIP decoding, the connection state machine, transports and a robot emulator.
