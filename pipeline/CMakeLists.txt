mavis_library(pipeline DEPS mavis_core nlohmann_json::nlohmann_json PRIVATE_DEPS yaml-cpp)
# The stage types wrap every module below this one.
foreach(module datasets capture quality recon splatting flight)
  if(TARGET mavis_${module})
    target_link_libraries(mavis_pipeline PUBLIC mavis_${module})
  endif()
endforeach()
