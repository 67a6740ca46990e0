"""Controllers: force-motion model, HFMC/JSC MPC on OSQP, plan interpolation, tracker node."""
