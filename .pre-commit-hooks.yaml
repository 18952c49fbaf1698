# pre-commit hooks for repositories that keep mocap-pipeline corpora or fixtures.
# In your .pre-commit-config.yaml:
#   - repo: <this repository's URL>
#     rev: <a tag or commit>
#     hooks:
#       - id: mocap-pipeline-validate
#         args: [--schema-only, path/to/corpus]     # add more folders as needed
- id: mocap-pipeline-validate
  name: validate mocap-pipeline corpora (schema and metadata)
  description: manifest JSON Schema, shard sizes, schemas and metadata; no frame data read
  entry: mocap-pipeline validate
  args: [--schema-only]
  language: python
  pass_filenames: false
  always_run: true
