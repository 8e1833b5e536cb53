name: negative_crew
actors:
  crew: -1
  ground: 2
