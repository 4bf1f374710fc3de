"""The native CausalTraj model, one module per component of the paper (see the native-model issue)."""
