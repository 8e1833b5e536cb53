name: duplicate_actor
actors:
  crew: [Hab-1, Hab-2]
  ground: [Earth-1, Hab-1]
