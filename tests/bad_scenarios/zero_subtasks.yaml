name: zero_subtasks
actors: {crew: 1}
subtasks: 0
