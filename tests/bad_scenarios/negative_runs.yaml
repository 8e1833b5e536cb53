name: negative_runs
actors: {crew: 1}
runs: -3
