cmake_minimum_required(VERSION 3.16)
project(dvs_msgs C CXX)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Event.msg" "msg/EventArray.msg"
  DEPENDENCIES std_msgs builtin_interfaces
)

# The ROS 2 wheels on PyPI export *__rosidl_generator_py targets whose include
# directories point into the wheel build container (/opt/python/...), which
# breaks the generate step. Drop those paths; on a normal ROS install there are
# none, so this does nothing there.
if(CMAKE_VERSION VERSION_GREATER_EQUAL 3.21)
  get_directory_property(_ibec3_imported IMPORTED_TARGETS)
  foreach(_target IN LISTS _ibec3_imported)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(_dirs)
      list(FILTER _dirs EXCLUDE REGEX "^/opt/python/")
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_dirs}")
    endif()
  endforeach()
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
