name: unknown_top
actors: {crew: 1}
polices:
  - name: random
