# Public DexRoam HDF5 episodes (one episode per .hdf5/.h5 file; schema in docs/dexroam_hdf5.md).
# Pattern for every source: `reader` is instantiated with hydra.utils.instantiate and must
# implement dexroam_train.data_adapters.reader.EpisodeReader (discover + read).
name: dexroam_hdf5
reader:
  _target_: dexroam_train.data_adapters.dexroam_hdf5.DexRoamHDF5Reader
  source_tag: auto         # auto (robot release schema -> robot, public alignment output -> human) | robot | human
  joint_range_check: true  # refuse recorded hand/head values outside the range (limits + margin)
  joint_range_margin: 0.35 # rad beyond the joint limits
  task: null               # task for all files of this source (else file attr `task`, else cfg.task)
  demonstrator_id: null
  bgr: true                # images are stored BGR despite the `rgb` name
  workers: ${workers}      # >1: read and encode that many episodes in parallel processes
  start_method: forkserver # how workers start: forkserver (libraries imported once) | spawn | fork
