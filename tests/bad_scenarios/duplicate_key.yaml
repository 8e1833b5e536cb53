name: duplicate_key
actors: {crew: 1}
runs: 2
seed: 1
runs: 3
