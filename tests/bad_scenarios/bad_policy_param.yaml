name: bad_policy_param
actors: {crew: 1}
policies:
  - name: random
  - name: linucb_hybrid
    alpah: 2.0
