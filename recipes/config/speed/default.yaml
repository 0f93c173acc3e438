# @package _global_
# One env collecting, eager losses, the torch threads the machine gives: TrainConfig's own settings.
