"""Drivers: the plugin API and the built-in MuJoCo simulation and LEAP Hand drivers."""
