"""The file layout of a LeRobot v3.0 dataset as this package writes it (paths relative to the
dataset root), shared by the writer and the dataset card."""

CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "unitree_g1_29dof"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
TASKS_PATH = "meta/tasks.parquet"
TERRAIN_PATH = "meta/terrain/terrain.obj"
VIDEO_CODEC = "h264"
