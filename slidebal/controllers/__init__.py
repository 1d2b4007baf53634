"""Balance controllers: the paper's sliding controller and the static-Jacobian baseline."""
