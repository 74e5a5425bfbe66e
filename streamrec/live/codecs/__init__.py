"""Wire formats: OSC packets and JSON / binary frame payloads <-> frames and events."""
