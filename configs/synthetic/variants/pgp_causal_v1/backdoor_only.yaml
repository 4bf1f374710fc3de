# pgp_causal_v1.yaml without the counterfactual: diffusion-backdoor strata of the lane-node encodings
# averaged in the traversal context, no subtraction.
model:
  init_args:
    model:
      init_args:
        counterfactual: null
