"""The flight report: figures and an HTML page from JSON-lines flight logs (real or simulated)."""
