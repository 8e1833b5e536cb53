name: unknown_policy
actors: {crew: 1}
policies:
  - name: random
  - name: linucb_hybird
