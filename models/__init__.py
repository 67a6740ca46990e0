"""Hand and scene models (MJCF and task files) and the loader that builds MuJoCo and Pinocchio/Coal models from one file."""
