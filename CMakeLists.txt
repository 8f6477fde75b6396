cmake_minimum_required(VERSION 3.18)
project(mocapkit LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

# nanobind's CMake package lives inside the Python package that the build installs.
find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)

# The core knows nothing of Python; it is a static library that the bindings wrap.
file(GLOB CORE_SOURCES CONFIGURE_DEPENDS cpp/mocapkit/*.cpp)
add_library(mocapkit_core STATIC ${CORE_SOURCES})
target_include_directories(mocapkit_core PUBLIC cpp)
set_target_properties(mocapkit_core PROPERTIES POSITION_INDEPENDENT_CODE ON)

nanobind_add_module(_core NB_STATIC cpp/bindings.cpp)
target_link_libraries(_core PRIVATE mocapkit_core)
install(TARGETS _core LIBRARY DESTINATION mocapkit)

# Type stubs of the compiled module, generated from the module just built by nanobind's
# stub generator (so they always describe it): the wheel ships this mocapkit/_core.pyi, and
# the copy committed as src/mocapkit/_core.pyi is kept equal to it by tests/test_core_stub.py
# (regenerate it with `python -m nanobind.stubgen -m mocapkit._core -o src/mocapkit/_core.pyi`).
nanobind_add_stub(
    _core_stub                               # the CMake target that writes the stub
    MODULE _core                             # imported as a top-level module from ...
    PYTHON_PATH $<TARGET_FILE_DIR:_core>     # ... the build folder, where _core was linked
    OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/_core.pyi  # written into the build folder
    DEPENDS _core)                           # rewritten whenever the module is rebuilt
# Installed beside the module; it takes the place of the committed copy in the wheel.
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/_core.pyi DESTINATION mocapkit)
