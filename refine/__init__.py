"""The optimisation refinement layer (numpy/scipy/osqp). Never imports torch."""
