"""The ground station's links to its vehicles: MAVSDK sessions, telemetry, commands, setpoints, logs, capture."""
