name: actor_list_duplicate
actors:
  - {name: A, kind: crew}
  - {name: B, kind: ground}
  - {name: A, kind: ground}
