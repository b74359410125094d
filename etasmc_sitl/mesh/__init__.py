"""The middleware between decentralized followers (Zenoh): messages, sessions, impairment, counters."""
