# A small study with the plugin's policy next to two built-ins (2 runs of one sol).
name: example_study
actors: {crew: 2, ground: 2}
subtasks: [navigate, manipulate, handle_sample]
clock: {duration_days: 1}
policies:
  - name: informed_static
  - name: linucb_hybrid
  - name: mean_softmax
    temperature: 0.3
runs: 2
seed: 7
