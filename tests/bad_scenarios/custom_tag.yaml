name: custom_tag
actors: !include actors.yaml
