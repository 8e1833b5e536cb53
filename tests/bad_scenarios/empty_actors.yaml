name: empty_actors
actors: []
