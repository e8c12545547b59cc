# model/: four library targets, one public include directory (include/insightmap/model).
#   insightmap_model_base (base.cmake)      tensors, parameter arena, safetensors I/O, config
#   insightmap_vision     (vision.cmake)    ViT + connector, timestep embedder, sin-cos tables, VAE
#   insightmap_tokenizer  (tokenizer.cmake) HF tokenizer.json byte-level BPE: encode, decode, train
#   insightmap_model      (llm.cmake)       MoT decoder, packed sequences, losses, Bagel model, KV cache,
#                                           decoding, flow sampling, AdamW (alias insightmap::model)
include(${CMAKE_CURRENT_SOURCE_DIR}/base.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/vision.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/tokenizer.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/llm.cmake)
