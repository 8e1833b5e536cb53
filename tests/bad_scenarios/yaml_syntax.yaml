name: yaml_syntax
actors: {crew: 1
runs: 2
