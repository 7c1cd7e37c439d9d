cmake_minimum_required(VERSION 3.10)
project(dandelion)

find_package(catkin REQUIRED COMPONENTS
  message_generation std_msgs geometry_msgs std_srvs visualization_msgs)

catkin_python_setup()

file(GLOB _msgs RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/msg ${CMAKE_CURRENT_SOURCE_DIR}/msg/*.msg)
file(GLOB _srvs RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/srv ${CMAKE_CURRENT_SOURCE_DIR}/srv/*.srv)
add_message_files(FILES ${_msgs})
add_service_files(FILES ${_srvs})
generate_messages(DEPENDENCIES std_msgs geometry_msgs)

# Sourcing devel/setup.bash puts the project's venv (.venv, made by `make setup`) first on PATH, so
# `#!/usr/bin/env python3` nodes run on the interpreter that sees rospy and the pinned PyPI set. The venv sits
# in the package's real directory (the workspace's source space is a farm of links to it).
get_filename_component(DANDELION_REAL_ROOT "${CMAKE_CURRENT_SOURCE_DIR}/package.xml" REALPATH)
get_filename_component(DANDELION_REAL_ROOT "${DANDELION_REAL_ROOT}" DIRECTORY)
catkin_add_env_hooks(50.dandelion_venv SHELLS sh DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/env-hooks)

catkin_package(CATKIN_DEPENDS message_runtime rospy std_msgs geometry_msgs std_srvs visualization_msgs)

file(GLOB _nodes ${CMAKE_CURRENT_SOURCE_DIR}/nodes/*)
catkin_install_python(PROGRAMS ${_nodes} DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
install(DIRECTORY launch config DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})

if(CATKIN_ENABLE_TESTING)
  find_package(rostest REQUIRED)
  file(GLOB _rostests ${CMAKE_CURRENT_SOURCE_DIR}/tests/ros/*.test)
  foreach(_t ${_rostests})
    add_rostest(${_t})
  endforeach()
endif()
