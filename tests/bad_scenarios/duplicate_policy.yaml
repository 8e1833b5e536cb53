name: duplicate_policy
actors: {crew: 1, ground: 1}
policies: [random, informed_static, random]
