name: unknown_actor_kind
actors:
  crew: 1
  grund: 2
