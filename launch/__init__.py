"""Launch files (YAML), one per experiment; `sim_rotate_sphere.yaml` is the default."""
