# Tests of train/ (insightmap_add_test, labels unit / integration / slow).
insightmap_add_test(test_train_units SOURCES test_train_units.cpp DEPS insightmap::train LABELS unit TIMEOUT 60)
insightmap_add_test(test_train_resume SOURCES test_train_resume.cpp DEPS insightmap::train LABELS unit TIMEOUT 300)
insightmap_add_test(test_train_kill SOURCES test_train_kill.cpp DEPS insightmap::train LABELS integration fault TIMEOUT 300)
add_dependencies(test_train_kill insightmap-train)
find_program(INSIGHTMAP_MPIRUN mpirun)
if(TARGET MPI::MPI_CXX AND INSIGHTMAP_MPIRUN)
  insightmap_add_test(test_train_mpi SOURCES test_train_mpi.cpp DEPS insightmap::train LABELS integration TIMEOUT 300)
  target_compile_definitions(test_train_mpi PRIVATE INSIGHTMAP_MPIRUN="${INSIGHTMAP_MPIRUN}")
  add_dependencies(test_train_mpi insightmap-train)
else()
  # Never silently absent: without OpenMPI the test exists and fails, saying what is missing.
  add_test(NAME test_train_mpi
           COMMAND sh -c "echo 'test_train_mpi: OpenMPI (libopenmpi-dev, mpirun) is missing; scripts/setup installs it' >&2; exit 1")
  set_tests_properties(test_train_mpi PROPERTIES LABELS integration)
endif()
insightmap_add_command_test(train_cli_help COMMAND $<TARGET_FILE:insightmap-train> --help LABELS unit)
insightmap_add_test(test_train_dagger SOURCES test_train_dagger.cpp DEPS insightmap::train LABELS unit TIMEOUT 300)
insightmap_add_test(test_train_recipe SOURCES test_train_recipe.cpp DEPS insightmap::train LABELS unit TIMEOUT 300)
