CREATE DATABASE prefect OWNER stylepredict;
