# @package _global_
env:
  name: ant_maze
# dataset: null -> antmaze-umaze; the maze follows the dataset (dataset=antmaze-large-play)
