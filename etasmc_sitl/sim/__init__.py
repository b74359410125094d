"""The simulator process: N vehicles (plant + PX4 shim each), one UDP port each, a speed factor."""
