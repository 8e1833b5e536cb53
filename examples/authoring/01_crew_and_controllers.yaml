# Step 1: the smallest valid scenario: a name and the actors.
# 3 crew in the habitat and 3 ground controllers on Earth; everything else takes the
# study's defaults (docs/scenarios.md lists every field and its default).
name: outpost
actors:
  crew: [Ada, Ben, Cy]
  ground: [Houston-1, Houston-2, Houston-3]
