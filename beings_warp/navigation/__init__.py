"""Navigation: the belief and its update, image similarity D, the motion model, the Monte Carlo MPC and its costs, the
priors, free-space paths, the last mile, and the Navigator that runs them each step."""
