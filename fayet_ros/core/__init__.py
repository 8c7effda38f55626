"""The numeric core, numpy only: the unknowns, the Fayet model, running sums, solvers,
estimator, uncertainty, priors, the fit check and the contact screening."""
