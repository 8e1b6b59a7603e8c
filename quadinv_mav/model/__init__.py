"""The paper's nonlinear quadrotor model (eqs 15-16) and its disturbances, for simulation."""
