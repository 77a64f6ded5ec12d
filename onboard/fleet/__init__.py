"""Many drives: replays on Ray (``ray_replay``), simulated fleet data (``drives``), the fleet
table (``report``) and one model merged from many (``merge``)."""
