ESFP_HPSTM_BATCH=32 ESFP_HPSTM_MODEL=hpstm-bodies.onnx esfp eval --split validation --profile complex --methods savgol,hpstm,hpstm-k2 --max-frames 30000 --threads 2 --json v_validation_complex.json
