name: python_tag
actors: {crew: 1}
runs: !!python/object/apply:os.system ["touch /tmp/mission_sim_pwned"]
