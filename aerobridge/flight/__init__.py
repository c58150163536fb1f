"""The flight layer: an async Vehicle API over native MAVSDK (the only package importing mavsdk)."""
