# @package _global_
env:
  name: halfcheetah
# dataset: null -> halfcheetah-medium, or the name of the file given as dataset_path
