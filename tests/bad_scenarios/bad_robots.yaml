name: bad_robots
actors: {crew: 1}
failures:
  every_ticks: 2.5
  robots: []
