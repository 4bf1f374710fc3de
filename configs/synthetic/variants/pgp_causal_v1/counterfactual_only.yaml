# pgp_causal_v1.yaml without the backdoor: the zero counterfactual on the target encoding and subtraction
# on the per-traversal context only.
model:
  init_args:
    model:
      init_args:
        backdoor: null
        n_strata: 1
