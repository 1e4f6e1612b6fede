"""What every process of a run needs besides the wire: atomic files, checkpoints, stats, bounded
waits, role names, children that die with their parent. Imports nothing of the project's."""
