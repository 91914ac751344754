# Repair the include paths that the ROS 2 Jazzy wheels hard-code into their imported targets.
#
# The wheels' `*__rosidl_generator_pyExport.cmake` files set INTERFACE_INCLUDE_DIRECTORIES to
# the Python and numpy include directories of the machine that built the wheels. Those paths do
# not exist here, and CMake refuses any imported target that names a non-existent path
# ("Imported target ... includes non-existent path"). scripts/setup.sh passes this file to every
# CMake package as `-DCMAKE_PROJECT_INCLUDE=<this file>`; at the end of the top-level directory
# it swaps each missing Python or numpy include path for this interpreter's own. Paths that
# exist are left alone, so a system ROS 2 install is unaffected. The venv is never edited.

if(CMAKE_VERSION VERSION_LESS 3.21)
  message(FATAL_ERROR "fix_wheel_include_dirs.cmake needs CMake >= 3.21 (have ${CMAKE_VERSION})")
endif()

get_property(_qfix_done GLOBAL PROPERTY QUAD_FIX_WHEEL_INCLUDES_REGISTERED)
if(NOT _qfix_done)
  set_property(GLOBAL PROPERTY QUAD_FIX_WHEEL_INCLUDES_REGISTERED TRUE)

  if(DEFINED Python3_EXECUTABLE)
    set(_qfix_python "${Python3_EXECUTABLE}")
  else()
    find_program(_qfix_python NAMES python3 REQUIRED)
  endif()
  execute_process(
    COMMAND "${_qfix_python}" -c
      "import sysconfig, numpy; print(sysconfig.get_paths()['include'] + ';' + numpy.get_include())"
    OUTPUT_VARIABLE _qfix_paths
    OUTPUT_STRIP_TRAILING_WHITESPACE
    RESULT_VARIABLE _qfix_rc)
  if(NOT _qfix_rc EQUAL 0)
    message(FATAL_ERROR "fix_wheel_include_dirs: '${_qfix_python}' cannot report its include "
                        "paths (is numpy installed in that interpreter?)")
  endif()
  list(GET _qfix_paths 0 QUAD_FIX_PYTHON_INCLUDE)
  list(GET _qfix_paths 1 QUAD_FIX_NUMPY_INCLUDE)

  # Walks a directory and its subdirectories; rewrites missing python/numpy include paths.
  function(_quad_fix_imported_includes dir)
    get_property(targets DIRECTORY "${dir}" PROPERTY IMPORTED_TARGETS)
    foreach(target IN LISTS targets)
      get_target_property(includes ${target} INTERFACE_INCLUDE_DIRECTORIES)
      if(NOT includes)
        continue()
      endif()
      set(fixed "")
      set(changed FALSE)
      foreach(path IN LISTS includes)
        if(NOT path MATCHES "^\\$<" AND NOT EXISTS "${path}")
          if(path MATCHES "/include/python3\\.[0-9]+$")
            set(path "${QUAD_FIX_PYTHON_INCLUDE}")
            set(changed TRUE)
          elseif(path MATCHES "/numpy/(_core|core)/include$")
            set(path "${QUAD_FIX_NUMPY_INCLUDE}")
            set(changed TRUE)
          endif()
        endif()
        list(APPEND fixed "${path}")
      endforeach()
      if(changed)
        set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${fixed}")
      endif()
    endforeach()
    get_property(subdirs DIRECTORY "${dir}" PROPERTY SUBDIRECTORIES)
    foreach(subdir IN LISTS subdirs)
      _quad_fix_imported_includes("${subdir}")
    endforeach()
  endfunction()

  cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}"
                 CALL _quad_fix_imported_includes "${CMAKE_SOURCE_DIR}")
endif()
