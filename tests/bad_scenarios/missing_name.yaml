actors: {crew: 1}
runs: 2
