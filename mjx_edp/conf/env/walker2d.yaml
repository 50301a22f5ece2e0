# @package _global_
env:
  name: walker2d
# dataset: null -> walker2d-medium, or the name of the file given as dataset_path
